"""etilc_ros: learning laws (pure core), the offline experiment, the ROS 2 nodes and the CLI."""
