"""Closed-loop supervision: monitors that act (slow down, stop, hand over), and what they prevent."""

from marmot_hub.supervision.actions import ACTIONS, Control, SafetyAction, build_action, register_action
from marmot_hub.supervision.driver import RecordedPrefix, SupervisedDriver
from marmot_hub.supervision.supervise import SCALES, SUPERVISION_FILE, SupervisionConfig, supervise_run, supervised_drive

__all__ = ["ACTIONS", "Control", "RecordedPrefix", "SCALES", "SUPERVISION_FILE", "SafetyAction", "SupervisedDriver",
           "SupervisionConfig", "build_action", "register_action", "supervise_run", "supervised_drive"]
