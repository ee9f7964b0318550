"""Thin rclpy shells: messages in, core calls, messages out."""
