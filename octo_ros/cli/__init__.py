"""Command-line tools of octo_ros: ``simulate`` (ROS-free closed loop) and ``launch_arm`` (the node graph).

Both share their options, validation, outputs and error handling through :mod:`octo_ros.cli.common`.
"""
