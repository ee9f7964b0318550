"""etilc_msgs_py: the topic contract on standard interfaces (names, QoS, converters)."""
