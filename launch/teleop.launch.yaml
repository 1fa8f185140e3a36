# The teleoperation graph, as `pneu-teleop run` starts it, for `ros2 launch`:
#   ros2 launch pneu_teleop teleop.launch.yaml [params_file:=FILE] [composed:=true]
#                                              [record:=DIR] [view:=true] [view_port:=8765]
# Every node reads its section of params_file (default: the installed config/teleop.yaml).
launch:
- arg:
    name: params_file
    default: $(find-pkg-share pneu_teleop)/config/teleop.yaml
    description: Scenario, a ROS 2 parameter file (one section per node)
- arg:
    name: composed
    default: 'false'
    description: 'true: the four nodes in one process (the graph executable)'
- arg:
    name: record
    default: ''
    description: 'Bag directory to record the run to (empty: no recorder)'
- arg:
    name: view
    default: 'false'
    description: 'true: live_view too, the graph in Foxglove at ws://127.0.0.1:view_port'
- arg:
    name: view_port
    default: '8765'
    description: Port of live_view's Foxglove WebSocket server
# the plant starts once every reader of its state has subscribed: the controller, the master
# (its first state anchors its trajectory), and the recorder and live_view when they run
# (graph_run.state_readers counts the same way, with the run observer)
- let:
    name: state_subscribers
    value: $(eval "2 + int(bool('$(var record)')) + int('$(var view)'.lower() in ('true', '1'))")

- node:
    pkg: pneu_teleop
    exec: master_reference
    name: master_reference
    output: screen
    unless: $(var composed)
    param:
    - from: $(var params_file)
- node:
    pkg: pneu_teleop
    exec: plant_simulator
    name: plant_simulator
    output: screen
    unless: $(var composed)
    param:
    - from: $(var params_file)
    - name: wait_for_subscribers
      value: $(var state_subscribers)
- node:
    pkg: pneu_teleop
    exec: controller
    name: controller
    output: screen
    unless: $(var composed)
    param:
    - from: $(var params_file)
- node:
    pkg: pneu_teleop
    exec: force_reflector
    name: force_reflector
    output: screen
    unless: $(var composed)
    param:
    - from: $(var params_file)

- node:
    pkg: pneu_teleop
    exec: graph
    output: screen
    if: $(var composed)
    param:
    - from: $(var params_file)
    - name: wait_for_subscribers
      value: $(var state_subscribers)

- node:
    pkg: pneu_teleop
    exec: recorder
    name: recorder
    output: screen
    if: $(eval "'$(var record)' != ''")
    param:
    - from: $(var params_file)
    - name: output
      value: $(var record)
    - name: scenario_file
      value: $(var params_file)

- node:
    pkg: pneu_teleop
    exec: live_view
    name: live_view
    output: screen
    if: $(var view)
    param:
    - from: $(var params_file)
    - name: port
      value: $(var view_port)
