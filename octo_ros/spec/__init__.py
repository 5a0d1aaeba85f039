"""The run specification, ROS-free: parameter specs and parameter files (:mod:`.params`), the package's
parameters and the objects built from them (:mod:`.settings`), and a validated run (:mod:`.run`:
``RunSettings`` and every check of it, reach included).
"""
