"""Safety state machine (layer L1, pure): ranked actions, interlocks, clear conditions.

See docs/safety.md for the state diagram, the interlock table and the ISO 7176-14 mapping.
"""

from hfmcd.safety.codes import Action, FaultCode
from hfmcd.safety.config import SafetyConfig
from hfmcd.safety.decision import Fault, SafetyDecision
from hfmcd.safety.inputs import NEVER_SEEN, SafetyInputs, advance_staleness
from hfmcd.safety.interlocks import INTERLOCKS, Interlock
from hfmcd.safety.monitor import SafetyMonitor, SafetyMonitorState

__all__ = [
    "INTERLOCKS",
    "NEVER_SEEN",
    "Action",
    "Fault",
    "FaultCode",
    "Interlock",
    "SafetyConfig",
    "SafetyDecision",
    "SafetyInputs",
    "SafetyMonitor",
    "SafetyMonitorState",
    "advance_staleness",
]
