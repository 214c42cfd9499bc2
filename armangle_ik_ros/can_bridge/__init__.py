"""CAN bridge to an MRJ-style 7-joint controller (python-can + cantools, no kinematics).

    bus = open_bus(interface="virtual", channel="mrj0", bitrate=1_000_000)
    bridge = CanBridge(bus, arm, BridgeConfig()); bridge.start(); bridge.enable(); bridge.command(q_rad)
"""
from .bridge import (
    BridgeConfig,
    BridgeError,
    BridgeState,
    CanBridge,
    CycleReference,
    EstopSendError,
    JointStatus,
    Measured,
)
from .bus import open_bus
from .joint_map import JointMap, LimitError
from .protocol import MrjCodec, ProtocolError
from .reflex import STEP_REFLEX_ROUNDING_COUNTS, WireStepReflex
from .supervision import REFLEXES, SupervisionConfig, Supervisor

__all__ = ["REFLEXES", "STEP_REFLEX_ROUNDING_COUNTS", "BridgeConfig", "BridgeError", "BridgeState", "CanBridge",
           "CycleReference", "EstopSendError", "JointMap", "JointStatus", "LimitError", "Measured", "MrjCodec",
           "ProtocolError", "SupervisionConfig", "Supervisor", "WireStepReflex", "open_bus"]
