# Fixtures and markers of the scenario harness (tests/harness): ros_domain_id, dds, procs, headctl.
import signal

pytest_plugins = ["harness.pytest_plugin"]

# A shell without job control starts background commands with SIGINT ignored, and an ignored signal
# stays ignored across exec: every node and script the tests start would then ignore the SIGINT that
# stops it (a ROS 2 node's normal shutdown) and be killed after the stop timeout instead. A handler
# (unlike SIG_IGN) is reset to the default in each child, so installing Python's own gives the
# children the default back, and pytest stays interruptible.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
