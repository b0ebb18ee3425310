"""The one plant factory: a batched plant of a backend for N vehicles in a scenario."""

from __future__ import annotations

from typing import Any

from quadsmc_gym.vehicle import VehicleParams
from quadsmc_gym.world.lab import World, get_world, world_air
from quadsmc_gym.world.scenarios import Scenario, get_scenario

__all__ = ["BACKENDS", "make_plant"]

BACKENDS = ("mujoco", "analytic")
"""The plants: ``mujoco`` (the embedded MJCF scene) and ``analytic`` (the paper's eq. 1)."""


def make_plant(backend: str, n: int, scenario: str | Scenario, vehicle: VehicleParams, *,
               physics_dt: float | None = None, ground_effect: bool = True,
               drag: str | None = None, payload_model: str | None = None,
               world: str | World = "ideal") -> Any:
    """The plant of ``backend`` for ``n`` vehicles in ``scenario`` (its payload and a fresh wind
    field).

    Args:
        backend: one of :data:`BACKENDS`.
        n: number of vehicles.
        scenario: a registered scenario name or a :class:`~quadsmc_gym.world.scenarios.Scenario`.
        vehicle: the vehicle parameters (at the control rate flown).
        physics_dt: the physics substep, s (None: the plant's default).
        ground_effect: the thrust gain near the floor.
        drag: analytic plant only: ``"airspeed"`` (drag on the air-relative velocity, as the
            MuJoCo plant; the default) or ``"paper"`` (eq. 1's K1 on the ground velocity, the
            paper's "purely mathematical model": the wind does not push the vehicle).
        payload_model: analytic plant only: ``"pendulum"`` (a swinging ball) or
            ``"quasistatic"`` (the ball's weight at the attach point); default the pendulum.
        world: ``"ideal"`` (the controllers' model), ``"lab"`` or a
            :class:`~quadsmc_gym.world.lab.World`: the plant's physics and the scenario's air
            as that world has them (:func:`~quadsmc_gym.world.lab.world_air`).
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; allowed: {', '.join(BACKENDS)}")
    sc = get_scenario(scenario)
    w = get_world(world)
    kw: dict[str, Any] = dict(n=n, payload=sc.make_payload(vehicle), vehicle=vehicle,
                              wind=world_air(w, sc.make_wind(), vehicle),
                              ground_effect=ground_effect, world=w)
    if physics_dt is not None:
        kw["physics_dt"] = float(physics_dt)
    if backend == "mujoco":
        if drag is not None or payload_model is not None:
            raise ValueError("drag and payload_model are options of the analytic plant; the "
                             "MuJoCo plant always has drag on airspeed and a swinging payload")
        from quadsmc_gym.plant.mujoco_plant import MujocoPlant

        return MujocoPlant(**kw)
    from quadsmc_gym.plant.analytic import AnalyticPlant

    return AnalyticPlant(**kw, drag=drag or "airspeed",
                         payload_model=payload_model or "pendulum")
