"""The built-in simulator: a leader walking a scenario, a chair, two UWB radios, a synthetic operator.

One module a concern, lowest first: :mod:`~app.sim.geometry` (frames, radio mounts, fusing the radios),
:mod:`~app.sim.seeding` (one seed, independent streams), :mod:`~app.sim.path` and
:mod:`~app.sim.scenarios` (where the leader walks), :mod:`~app.sim.chair` (the base's dynamics),
:mod:`~app.sim.uwb` (the sensor model), :mod:`~app.sim.world` (all of it on one clock, plus the loop's
port adapters), :mod:`~app.sim.perception` and :mod:`~app.sim.demonstrator` (the synthetic operator).
See ``docs/simulator.md``.
"""

from app.sim.chair import Chair, ChairConfig, ChairState
from app.sim.demonstrator import Demonstrator, DemonstratorConfig
from app.sim.geometry import DEFAULT_MOUNTS, RadioMount, estimate_leader, wrap_angle
from app.sim.path import LeaderPath, load_leader_csv
from app.sim.perception import LeaderTracker, PerceptionConfig
from app.sim.scenarios import SCENARIOS, make_leader_path
from app.sim.uwb import UwbRadio, UwbSensorConfig
from app.sim.world import SimBase, SimConfig, SimUwbSource, SimWorld

__all__ = [
    "DEFAULT_MOUNTS",
    "SCENARIOS",
    "Chair",
    "ChairConfig",
    "ChairState",
    "Demonstrator",
    "DemonstratorConfig",
    "LeaderPath",
    "LeaderTracker",
    "PerceptionConfig",
    "RadioMount",
    "SimBase",
    "SimConfig",
    "SimUwbSource",
    "SimWorld",
    "UwbRadio",
    "UwbSensorConfig",
    "estimate_leader",
    "load_leader_csv",
    "make_leader_path",
    "wrap_angle",
]
