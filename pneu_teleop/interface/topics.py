"""
The graph's topics (DESIGN section 3): names, message types and the joint name.

Every other module takes these from here: the nodes, the recorder, the bag layout and the
analysis. The names are the defaults; all are remappable.
"""

JOINT = 'insertion'

# the six control topics, by role
TOPICS = {
    'reference': '/master/reference',
    'state': '/slave/joint_states',
    'command': '/slave/pressure_command',
    'force': '/slave/force',
    'estimate': '/controller/disturbance_estimate',
    'feedback': '/master/force_feedback',
}
# the controller's delay estimate (geometry_msgs/Vector3Stamped, stamp = the state's):
# x = estimate (samples), y = confidence (0..1), z = the N in use (samples)
DELAY_ESTIMATE = '/controller/delay_estimate'
DIAGNOSTICS = '/diagnostics'
PARAMETER_EVENTS = '/parameter_events'
CLOCK = '/clock'

# every topic's type: a recorder subscribes from the start, without waiting for discovery
# to report the type (that can take one ~3 s announcement period)
TOPIC_TYPES = {
    TOPICS['reference']: 'trajectory_msgs/msg/JointTrajectory',
    TOPICS['state']: 'sensor_msgs/msg/JointState',
    TOPICS['command']: 'sensor_msgs/msg/FluidPressure',
    TOPICS['force']: 'geometry_msgs/msg/WrenchStamped',
    TOPICS['estimate']: 'geometry_msgs/msg/WrenchStamped',
    TOPICS['feedback']: 'geometry_msgs/msg/WrenchStamped',
    DELAY_ESTIMATE: 'geometry_msgs/msg/Vector3Stamped',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    PARAMETER_EVENTS: 'rcl_interfaces/msg/ParameterEvent',
    CLOCK: 'rosgraph_msgs/msg/Clock',
}

# what the live view forwards, by the role its view_rate parameter is named after
VIEWED_TOPICS = {**TOPICS, 'diagnostics': DIAGNOSTICS, 'parameter_events': PARAMETER_EVENTS}

# the services the live view's panels call: (service name relative to its node, type)
NODE_SERVICES = {
    'controller': (('reset_fault', 'std_srvs/srv/Trigger'), ('enable', 'std_srvs/srv/SetBool')),
}

# their definitions, as ros2msg text for the Foxglove service schemas (std_srvs, Jazzy;
# test_live_view checks them against rclpy's field lists)
SERVICE_DEFINITIONS = {
    'std_srvs/srv/Trigger': ('', 'bool success\nstring message\n'),
    'std_srvs/srv/SetBool': ('bool data\n', 'bool success\nstring message\n'),
}
