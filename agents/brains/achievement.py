"""Achievement reporting (paper §6.1, eq 7): what a worker measured over one monitoring
interval T_m and what it expected in the best case (RA and RA′).  The tallies here count
and measure RA; RA′ comes from the one definition the monitoring side also uses,
:func:`agents.coordination.monitoring.expected_achievement`.

Sub-categories (the team file's ``achievement_weights``)
    planner
        ``plan.plans``   plans made (local-world assignments, incl. "none left") vs plans
                         requested (explorers asking for work) in the interval;
        ``comm.acked``   area assignments answered by the explorer vs area assignments sent,
                         each counted in the interval its answer came in (or in which it
                         went a whole T_m unanswered);
    explorer
        ``sense.area``   m² the robot newly mapped itself vs the best case: what it would
                         have mapped at its nominal speed, ``area · v_nom·t_cmd / distance``
                         (the mapping rate of a line scanner on the move scales with the
                         speed) — and, for the time its scans came back empty while it had
                         work (a dead laser), ``ρ`` m²/s
                         (:data:`~agents.coordination.monitoring.FLOOR_RATE`) that any
                         working scanner would have mapped.  Driving through known space
                         maps nothing and expects nothing (not judged);
        ``act.distance`` metres driven vs ``v_nom · t_work``;
        ``act.speed``    average speed while a path was commanded vs ``v_nom`` (m/s);
        ``comm.acked``   patches acknowledged vs patches sent.

    ``t_work`` is the time the explorer had a job (a local world to reach or cover),
    ``t_cmd`` the time with a path commanded, ``t_blind`` the time with work while its scans
    returned nothing.  A wheeled explorer's time on bog is left out (it is not rated for
    that terrain; reallocation rule 5 deals with bog).  A robot with nothing to do expects
    0 and is not judged (see :mod:`agents.coordination.monitoring`).  Time spent waiting for other
    robots to clear the way is not expected to map anything.

Why these discriminate (with the team file's weights, sense 0.9 / act 0.1): a healthy
explorer drives at its nominal speed whenever it moves (sense ≈ act ≈ 1, also when other
robots hold it up, since waiting is not commanded motion); one degraded to a factor f maps
at f of its best case and drives at f·v_nom (TES ≈ OTES ≈ f = 0.3 < OTES_T = 0.4, PP from
the first interval); a robot whose laser died maps nothing and holds still (sense = 0 against
the floor, act = 0: TES = 0), one whose drive stalled neither moves nor maps (TES = 0) — both
below TES_T = 0.15 (PF).
"""

from __future__ import annotations

from dataclasses import dataclass

from agents.coordination.monitoring import expected_achievement
from agents.coordination.team import RobotConfig
from protocol.bodies import AchievementEntry


@dataclass(slots=True)
class ExplorerTally:
    """An explorer's counters over the current interval: ``area_m2`` newly mapped,
    ``distance_m`` driven, and the sim seconds ``t_work``, ``t_blind``, ``t_cmd`` (module
    docstring); patches ``sent`` and ``acked``."""

    area_m2: float = 0.0
    distance_m: float = 0.0
    t_work: float = 0.0
    t_blind: float = 0.0
    t_cmd: float = 0.0
    sent: int = 0
    acked: int = 0

    def entries(self, robot: RobotConfig, task: str = "explorer") -> tuple[AchievementEntry, ...]:
        """RA (measured) and RA′ (:func:`~agents.coordination.monitoring.expected_achievement`,
        at ``robot``'s nominal speed) per sub-category."""
        exp = expected_achievement(
            "explorer", messages_sent=self.sent, nominal_speed_m_per_s=robot.speed,
            mapped_m2=self.area_m2, driven_m=self.distance_m, work_s=self.t_work,
            commanded_s=self.t_cmd, blind_s=self.t_blind,
        )
        speed = self.distance_m / self.t_cmd if self.t_cmd > 0 else 0.0
        return (
            AchievementEntry(task=task, category="sense", sub="area", value=self.area_m2,
                             expected=exp["sense"]["area"]),
            AchievementEntry(task=task, category="act", sub="distance", value=self.distance_m,
                             expected=exp["act"]["distance"]),
            AchievementEntry(task=task, category="act", sub="speed", value=speed,
                             expected=exp["act"]["speed"]),
            AchievementEntry(task=task, category="comm", sub="acked", value=float(self.acked),
                             expected=exp["comm"]["acked"]),
        )


@dataclass(slots=True)
class PlannerTally:
    """A planner's counters over the current interval."""

    requested: int = 0
    made: int = 0
    sent: int = 0
    answered: int = 0

    def entries(self, task: str = "planner") -> tuple[AchievementEntry, ...]:
        """RA (measured) and RA′ (:func:`~agents.coordination.monitoring.expected_achievement`)
        per sub-category."""
        exp = expected_achievement("planner", messages_sent=self.sent,
                                   plans_requested=self.requested)
        return (
            AchievementEntry(task=task, category="plan", sub="plans",
                             value=float(min(self.made, self.requested)),
                             expected=exp["plan"]["plans"]),
            AchievementEntry(task=task, category="comm", sub="acked",
                             value=float(min(self.answered, self.sent)),
                             expected=exp["comm"]["acked"]),
        )
