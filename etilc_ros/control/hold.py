"""The simulated arm's realtime tick schedule, without ROS: which period of the wall-clock grid a
tick is, and how many trial steps it owes (the simulator node's `tick`)."""

from __future__ import annotations


class TickSchedule:
    """Ticks on one grid of instants `base + i dt`. The first tick fixes the grid (it follows the
    timer's own phase). A tick that runs late but within its period is still that period's tick
    (1 step); only a stall past whole periods adds (late) steps, one per period missed."""

    def __init__(self, dt_ns: int) -> None:
        self.dt_ns = dt_ns
        self.index = 0  # the period of the last tick
        self.base_ns = 0

    def advance(self, now_ns: int) -> int:
        """The tick at `now_ns`: the steps it owes (at least 1)."""
        if self.index == 0:
            self.base_ns = now_ns - self.dt_ns
        index = self.index + 1
        behind_ns = now_ns - (self.base_ns + index * self.dt_ns)
        if behind_ns >= self.dt_ns:
            index += behind_ns // self.dt_ns
        steps = int(index - self.index)
        self.index = index
        return steps

    @property
    def stamp_ns(self) -> int:
        """The instant of the last tick's period: the stamp of the state it publishes."""
        return self.base_ns + self.index * self.dt_ns
