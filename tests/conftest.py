# Fixtures and markers of the scenario harness (tests/harness): ros_domain_id, dds, procs, headctl.
pytest_plugins = ["harness.pytest_plugin"]
