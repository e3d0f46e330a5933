"""Meeting other tools: ROS bags in (import), datasets out (export)."""
