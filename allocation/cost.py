"""The cost function of eqs. 12-17: f_cost = k1 F_con/AP + k2 F_auton + k3 Disp^All + k4 Disp^Res.

Each term is in [0, 1] before weighting, and the weights are validated to sum to 1.
- F_con/AP (eq. 13): link quality over a reference threshold, capped at 1.
- F_auton (eq. 15 as printed mixes units; this is our normalized version): the share of the
  robot's remaining energy still left after it drives to the task and from there back to the
  access point, 0 when that trip needs more than it has.
- Disp^Res (eq. 16): 1 when the resource the task needs answers OK.
- Disp^All (eq. 17): the AND of all the robot's resources.
Hard constraints: a robot that cannot reach the task and then the access point on its energy,
has no link, lacks the task's resource, or is busy with a task it keeps, scores 0 for that task
and is not given it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from allocation.errors import AllocationError, finite_point


@dataclass(frozen=True)
class CostWeights:
    """k1 link, k2 autonomy, k3 all resources, k4 the task's resource; they sum to 1."""

    k1: float = 0.25
    k2: float = 0.25
    k3: float = 0.25
    k4: float = 0.25

    def __post_init__(self):
        ks = (self.k1, self.k2, self.k3, self.k4)
        if not all(np.isfinite(k) and k >= 0 for k in ks):
            raise AllocationError(f"weights must be finite and >= 0, got {ks}")
        if abs(sum(ks) - 1.0) > 1e-6:
            raise AllocationError(f"weights k1..k4 must sum to 1, got {sum(ks):.6f}")


@dataclass
class RobotState:
    """What the cost function needs about a robot.

    battery: remaining energy as a share of a full battery [0, 1]; link: radio link quality
    [0, 1] to the access point or a connected teammate; resources: name -> answers OK;
    energy_per_m: share of a full battery one metre of driving costs; busy: it holds a task
    already (one of the team on its way to a goal it keeps): it owns its area S^k still, but
    bids on nothing and is given nothing.
    """

    id: int
    position: tuple[float, float]
    battery: float = 1.0
    link: float = 1.0
    resources: dict[str, bool] = field(default_factory=lambda: {"lidar": True, "camera": True})
    energy_per_m: float = 0.002
    busy: bool = False

    def __post_init__(self):
        # Ids are ordered (ties go to the lower one): None raised a bare TypeError deep in
        # the allocation, and a name beside a number would wherever two were compared.
        if isinstance(self.id, (bool, np.bool_)) or not isinstance(self.id, (int, np.integer)):
            raise AllocationError(f"robot id must be an integer, got {self.id!r}")
        if finite_point(self.position) is None:
            raise AllocationError(f"robot {self.id}: position must be a finite (x, y)")
        for name in ("battery", "link", "energy_per_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise AllocationError(f"robot {self.id}: {name} must be a number, got {value!r}")
        if not 0 <= self.battery <= 1:
            raise AllocationError(f"robot {self.id}: battery {self.battery} is outside [0, 1]")
        if not 0 <= self.link <= 1:
            raise AllocationError(f"robot {self.id}: link {self.link} is outside [0, 1]")
        if not self.energy_per_m >= 0:
            raise AllocationError(f"robot {self.id}: energy_per_m must be >= 0")
        if not isinstance(self.busy, (bool, np.bool_)):
            raise AllocationError(f"robot {self.id}: busy must be True or False, got "
                                  f"{self.busy!r}")
        # A name's answer is used as it is: "no" would read as OK.
        if not (isinstance(self.resources, dict)
                and all(isinstance(v, (bool, np.bool_)) for v in self.resources.values())):
            raise AllocationError(f"robot {self.id}: resources must map names to True or False, "
                                  f"got {self.resources!r}")


def cost_matrix(robots: list[RobotState], d_task: np.ndarray, d_task_ap: np.ndarray, *,
                weights: CostWeights, link_ref: float = 0.5, resource: str = "lidar",
                reserve: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """(R, T) f_cost and (R, T) feasibility, from robot-to-task distances d_task (R, T) and
    the distances of the way back from each task, d_task_ap: (T,) to the access point, or
    (R, T) per robot."""
    battery = np.array([r.battery for r in robots])[:, None]
    link = np.array([r.link for r in robots])[:, None]
    per_m = np.array([r.energy_per_m for r in robots])[:, None]
    has_res = np.array([bool(r.resources.get(resource, False)) for r in robots])[:, None]
    busy = np.array([bool(r.busy) for r in robots])[:, None]
    all_res = np.array([all(r.resources.values()) for r in robots])[:, None]
    need = per_m * (d_task + np.broadcast_to(d_task_ap, d_task.shape)) + reserve
    with np.errstate(divide="ignore", invalid="ignore"):
        f_auton = np.where(battery > 0, np.clip((battery - need) / battery, 0, 1), 0.0)
    f_con = np.clip(link / link_ref, 0, 1)
    feasible = (need <= battery) & (link > 0) & has_res & ~busy & np.isfinite(d_task)
    f = (weights.k1 * f_con + weights.k2 * f_auton + weights.k3 * all_res +
         weights.k4 * has_res)
    return np.where(feasible, f, 0.0), feasible
