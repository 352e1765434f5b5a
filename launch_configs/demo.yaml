# Demo graph for `headctl launch launch_configs/demo.yaml` (ROS 2 YAML launch format, also valid for
# `ros2 launch` given packages of these names).
#   talker        std_msgs/String on `chatter`, remapped here to `greetings`; respawns when it exits.
#   pose_listener the runtime's demo subscriber.
# Try:  headctl launch launch_configs/demo.yaml rate_hz:=5
#       headctl topic echo /greetings
launch:
- arg: {name: rate_hz, default: "2.0", description: "how often the talker publishes, Hz"}
- arg: {name: prefix, default: "hello from HEAD", description: "text the talker sends before its counter"}
- arg: {name: respawn_delay_s, default: "1.0", description: "seconds before a dead talker is restarted"}
- node:
    pkg: demo_nodes
    exec: talker
    name: talker
    param:
    - {name: rate_hz, value: $(var rate_hz)}
    - {name: prefix, value: $(var prefix)}
    remap:
    - {from: chatter, to: greetings}
    respawn: true
    respawn_delay: $(var respawn_delay_s)
    output: screen
- node:
    pkg: demo_nodes
    exec: pose_listener
    name: pose_listener
    output: screen
