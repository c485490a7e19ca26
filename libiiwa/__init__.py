"""libiiwa: a Python client for KUKA LBR iiwa robots running the libiiwa cabinet application,
or the libiiwa cabinet emulator.

    from libiiwa import LibIiwa
    with LibIiwa.connect("127.0.0.1") as iiwa:      # the emulator daemon; LibIiwa() waits for a real cabinet
        iiwa.command_joint_position([0, 0.5, 0, -1.2, 0, 0.8, 0])
        print(iiwa.state().joint_position)
"""

from .client import LibIiwa, utils
from .errors import (
    CommandRejected, FrameSizeError, IiwaError, InvalidArgument, LinkClosed, LinkError, LinkTimeout,
    PeerRefused, ProtocolError,
)
from .protocol import (
    API_VERSION, CartesianDOF, CartesianPlane, Codec, Command, CommunicationMode, ControlInterface,
    ControlMode, Error, ExecutionType, MotionType,
)
from .state import RobotState

__version__ = "0.2.0"

__all__ = [
    "LibIiwa", "utils", "RobotState", "API_VERSION", "Command", "Error", "CommunicationMode", "MotionType",
    "ControlInterface", "ControlMode", "ExecutionType", "CartesianDOF", "CartesianPlane", "Codec",
    "IiwaError", "InvalidArgument", "LinkError", "LinkClosed", "LinkTimeout", "PeerRefused",
    "ProtocolError", "FrameSizeError", "CommandRejected",
]
