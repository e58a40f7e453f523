"""PX4's mission protocol (``MavlinkMissionManager``, ``src/modules/mavlink/mavlink_mission.cpp``) with
an empty plan: MISSION_REQUEST_LIST -> MISSION_COUNT 0 (for mission, fence and rally alike), uploads
(MISSION_COUNT) refused with MAV_MISSION_UNSUPPORTED, MISSION_CLEAR_ALL accepted - enough for ground
stations and MAVSDK to finish their initial sync. Messages for another system/component are ignored.
"""

from __future__ import annotations

from typing import Any

from .mavlink_main import MavlinkOutput, mavlink, target_ok_component

__all__ = ["MavlinkMissionManager"]


class MavlinkMissionManager:
    """The empty-plan mission protocol, replying through a :class:`MavlinkOutput`."""

    def __init__(self, out: MavlinkOutput) -> None:
        self.out = out

    def on_mission_request_list(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if target_ok_component(msg.target_system, msg.target_component):
            self.out.send(self.out.mav.mission_count_encode(src[0], src[1], 0, int(msg.mission_type)))

    def on_mission_count(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if target_ok_component(msg.target_system, msg.target_component):
            self.out.send(self.out.mav.mission_ack_encode(src[0], src[1], mavlink.MAV_MISSION_UNSUPPORTED,
                                                          int(msg.mission_type)))

    def on_mission_clear_all(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if target_ok_component(msg.target_system, msg.target_component):
            self.out.send(self.out.mav.mission_ack_encode(src[0], src[1], mavlink.MAV_MISSION_ACCEPTED,
                                                          int(msg.mission_type)))
