"""What a node process does once before its loop runs (octo_ros.ros.executor), without spinning."""
import subprocess
import sys
import textwrap


def test_priming_the_log_callers_maps_every_loaded_module_before_the_first_log_call():
    """rclpy's logger names its caller through inspect.getframeinfo, whose first call in a process maps every
    loaded module to its file (a 33 ms stall in a real-time loop). After prime_log_callers the map holds every
    module loaded so far, so the first warning of a run finds them mapped; before it, none is. A fresh
    interpreter, so that no earlier call has filled the map."""
    code = textwrap.dedent("""
        import inspect, sys
        import numpy, rclpy.logging
        from octo_ros.ros.executor import prime_log_callers
        files = {inspect.getabsfile(m) for m in (numpy, rclpy.logging, inspect)}
        before = files & set(inspect.modulesbyfile)
        prime_log_callers()
        after = files & set(inspect.modulesbyfile)
        print(len(before), len(after), len(files))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["0", "3", "3"]
