"""The QoS of :mod:`pneu_teleop.interface.qos` (DESIGN section 3) as rclpy profiles."""

import functools

from pneu_teleop.interface import qos as interface_qos
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy


@functools.lru_cache(maxsize=None)
def qos_profile(spec):
    """
    Return the rclpy profile of an interface QoS.

    :param spec: a :class:`pneu_teleop.interface.qos.Qos`
    :returns: the :class:`rclpy.qos.QoSProfile`
    """
    reliability = ReliabilityPolicy.RELIABLE if spec.reliable else \
        ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=spec.depth,
                      reliability=reliability)


PUBLISH_QOS = qos_profile(interface_qos.PUBLISH)
CONTROL_QOS = qos_profile(interface_qos.CONTROL)
RECORD_QOS = qos_profile(interface_qos.RECORD)
LOCKSTEP_QOS = qos_profile(interface_qos.LOCKSTEP)


def publish_qos(lockstep):
    """
    Return the profile of a control-topic writer (:func:`interface.qos.publish_qos`).

    :param lockstep: every sample counts
    :returns: the profile
    """
    return qos_profile(interface_qos.publish_qos(lockstep))


def record_qos(lockstep):
    """
    Return the profile of a reader that must see every sample (recorder, run observer).

    :param lockstep: the graph runs in lockstep
    :returns: the profile
    """
    return qos_profile(interface_qos.record_qos(lockstep))


def input_qos(lockstep):
    """
    Return the profile of a control-loop input (:func:`interface.qos.input_qos`).

    :param lockstep: every sample counts, in stamp order (else the newest does)
    :returns: the profile
    """
    return qos_profile(interface_qos.input_qos(lockstep))
