"""The message enums meet the planner's own only in conversions: every value maps, both ways."""
from __future__ import annotations

from rhomorph_msgs.action import Reconfigure
from rhomorph_msgs.msg import MagnetCommand

from rhomorph_planner import conversions as cv
from rhomorph_planner.fleet_io import Feedback, Magnet, Phase


def test_every_phase_maps_to_its_own_action_constant_and_back() -> None:
    consts = {getattr(Reconfigure.Feedback, n) for n in dir(Reconfigure.Feedback) if n.startswith("PHASE_")}
    assert set(cv.PHASE_TO_MSG) == set(Phase)
    assert set(cv.PHASE_TO_MSG.values()) == consts and len(consts) == len(Phase)
    for phase in Phase:
        assert cv.PHASE_FROM_MSG[cv.PHASE_TO_MSG[phase]] is phase
        assert cv.PHASE_TO_MSG[phase] == getattr(Reconfigure.Feedback, f"PHASE_{phase.name}")
    assert cv.phase_name(Reconfigure.Feedback.PHASE_MORPH_BACK) == "morph back"
    assert cv.phase_name(99) == "99"
    fb = cv.feedback_to_msg(Feedback(0, 1, Phase.DISCONNECT, None, None))
    assert fb.phase == Reconfigure.Feedback.PHASE_DISCONNECT


def test_every_magnet_action_maps_to_its_command_constant() -> None:
    msg = cv.magnet_msg([Magnet.KEEP, Magnet.HOLD, Magnet.RELEASE, Magnet.KEEP])
    assert list(msg.edges) == [MagnetCommand.KEEP, MagnetCommand.HOLD, MagnetCommand.RELEASE, MagnetCommand.KEEP]
    assert set(cv.MAGNET_TO_MSG) == set(Magnet)
