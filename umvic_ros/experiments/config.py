"""Experiment files: ``config/experiments/NAME.yaml``.

One file per experiment; every key is optional except ``world`` and ``duration``::

    description: what the run shows (free text)
    world: phri                 # config/worlds/phri.yaml (the simulator's world)
    world_overrides: {}         # mapping merged over the world file (robustness sweeps)
    duration: 20.0              # s of sim time
    mode: lockstep              # lockstep | realtime (umvic_experiment --mode overrides)
    controller: umvic           # a registered controller (umvic_experiment --controller overrides)
    seed: 0                     # simulator noise seed
    sim: {truth_decimation: 1}  # further sea_arm_sim ROS parameters
    controller_params:          # merged over config/umvic.yaml's ros__parameters (mappings
      trigger: {force_threshold: 8.0}   # merge key by key, lists and scalars replace)
    metrics: []                 # extra metric sets (umvic_ros.experiments.metric_sets.EXTRA_METRICS)
    wall_timeout: 600           # s, a run that takes longer is stopped and fails

Unknown keys are refused, as are values of the wrong type, so that a typo never silently runs
another experiment. The controller parameters themselves are validated by the controller
node at start (its loader), and a refusal there fails the run with the node's message.
"""

from __future__ import annotations

import copy
import hashlib
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import yaml

from umvic_ros.params.schema import PARAMS
from umvic_ros.runtime.topics import MODES
from umvic_ros.paths import config_path

CONTROLLER_NODE = "umvic_controller"

_TYPES: dict[str, tuple[type, ...]] = {
    "description": (str,),
    "world": (str,),
    "world_overrides": (dict,),
    "duration": (int, float),
    "mode": (str,),
    "controller": (str,),
    "seed": (int,),
    "sim": (dict,),
    "controller_params": (dict,),
    "metrics": (list,),
    "wall_timeout": (int, float),
}


class ExperimentError(ValueError):
    """An experiment file or option is invalid; the message names the file and the key."""


@dataclass(frozen=True)
class Experiment:
    """A validated experiment (see the module docstring for the keys)."""

    name: str
    world: str
    duration: float
    mode: str = "lockstep"
    controller: str | None = None
    seed: int = 0
    description: str = ""
    world_overrides: dict = field(default_factory=dict)
    sim: dict = field(default_factory=dict)
    controller_params: dict = field(default_factory=dict)
    metrics: tuple[str, ...] = ()
    wall_timeout: float | None = None
    source: Path | None = None

    def with_options(self, *, controller: str | None = None, mode: str | None = None,
                     duration: float | None = None, seed: int | None = None) -> "Experiment":
        """A copy with the command-line overrides applied (None keeps the file's value)."""
        changes: dict[str, Any] = {}
        if controller is not None:
            changes["controller"] = controller
        if mode is not None:
            changes["mode"] = mode
        if duration is not None:
            changes["duration"] = float(duration)
        if seed is not None:
            changes["seed"] = int(seed)
        out = replace(self, **changes)
        out.validate()
        return out

    def validate(self) -> None:
        """Check the values.

        Raises:
            ExperimentError: mode not in ``MODES``, duration not finite and > 0, wall_timeout
                not > 0, no ``config/worlds/<world>.yaml``, or a negative seed.
        """
        where = f"experiment {self.name}"
        if self.mode not in MODES:
            raise ExperimentError(f"{where}: mode {self.mode!r} is not one of {list(MODES)}")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ExperimentError(f"{where}: duration {self.duration} must be a finite number > 0 (s)")
        if self.wall_timeout is not None and not self.wall_timeout > 0:
            raise ExperimentError(f"{where}: wall_timeout {self.wall_timeout} must be > 0 (s)")
        if not config_path("worlds", f"{self.world}.yaml").is_file():
            known = sorted(p.stem for p in config_path("worlds").glob("*.yaml"))
            raise ExperimentError(f"{where}: no world {self.world!r} in config/worlds (known: {known})")
        if self.seed < 0:
            raise ExperimentError(f"{where}: seed {self.seed} must be >= 0")


def experiment_path(name_or_path: str | Path) -> Path:
    """``config/experiments/NAME.yaml`` for a name, or the path itself for a ``.yaml`` path."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml"):
        return p
    return config_path("experiments", f"{name_or_path}.yaml")


def experiment_names() -> list[str]:
    """The experiments shipped in config/experiments."""
    return sorted(p.stem for p in config_path("experiments").glob("*.yaml"))


def load_experiment(name_or_path: str | Path) -> Experiment:
    """Load and validate an experiment by name or path.

    Raises:
        ExperimentError: missing file, unknown key, wrong type or invalid value.
    """
    path = experiment_path(name_or_path)
    if not path.is_file():
        raise ExperimentError(f"no experiment file {path} (known: {experiment_names()})")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ExperimentError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, Mapping):
        raise ExperimentError(f"{path}: must be a mapping of the keys {sorted(_TYPES)}")
    unknown = sorted(set(data) - set(_TYPES))
    if unknown:
        raise ExperimentError(f"{path}: unknown keys {unknown}; known: {sorted(_TYPES)}")
    for key in ("world", "duration"):
        if key not in data:
            raise ExperimentError(f"{path}: missing key {key!r}")
    for key, value in data.items():
        types = _TYPES[key]
        if isinstance(value, bool) or not isinstance(value, types):
            names = " or ".join(t.__name__ for t in types)
            raise ExperimentError(f"{path}: {key} must be {names}, got {value!r}")
    exp = Experiment(
        name=path.stem,
        world=data["world"],
        duration=float(data["duration"]),
        mode=data.get("mode", "lockstep"),
        controller=data.get("controller"),
        seed=int(data.get("seed", 0)),
        description=data.get("description", ""),
        world_overrides=copy.deepcopy(data.get("world_overrides") or {}),
        sim=copy.deepcopy(data.get("sim") or {}),
        controller_params=copy.deepcopy(data.get("controller_params") or {}),
        metrics=tuple(data.get("metrics") or ()),
        wall_timeout=float(data["wall_timeout"]) if "wall_timeout" in data else None,
        source=path,
    )
    exp.validate()
    return exp


def merge(base: Mapping, over: Mapping) -> dict:
    """Deep merge: mappings merge key by key, everything else in ``over`` replaces."""
    out = copy.deepcopy(dict(base))
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def controller_parameters(exp: Experiment, base_file: Path | None = None) -> dict:
    """The controller's ``ros__parameters`` for ``exp``: config/umvic.yaml + overrides + the
    controller name, the loop mode that matches the experiment's mode (``state_triggered``
    in lockstep, ``timer`` in realtime: the QoS of the two sides must match) and
    ``autostart: true``."""
    base_file = base_file or config_path("umvic.yaml")
    data = yaml.safe_load(base_file.read_text()) or {}
    try:
        params = data[CONTROLLER_NODE]["ros__parameters"]
    except (KeyError, TypeError):
        raise ExperimentError(f"{base_file}: no {CONTROLLER_NODE}.ros__parameters") from None
    params = merge(params, exp.controller_params)
    if exp.controller is not None:
        params["controller"] = exp.controller
    loop_mode = "state_triggered" if exp.mode == "lockstep" else "timer"
    params = merge(params, {"loop": {"mode": loop_mode}})
    params["autostart"] = True  # the managed node configures and activates itself (an unattended run)
    return params


def world_hash(world: str) -> str:
    """sha256 of config/worlds/WORLD.yaml (the simulator's ``world_hash``)."""
    return hashlib.sha256(config_path("worlds", f"{world}.yaml").read_bytes()).hexdigest()


def run_meta(exp: Experiment, params: Mapping, tau_max, **extra) -> dict:
    """What a run was, stored with its bag (custom_data) and read back by ``bags.run.Run``.

    Args:
        exp: the experiment; params: the controller's ``ros__parameters``;
        tau_max: the actuator limits (Nm) in ``params["joints"]`` order; extra: more keys.
    Returns:
        experiment, world, world_hash, controller, mode, seed, duration, joints, the command limit
        per joint (``tau_max``: the actuator limit or ``safety.torque_limit``), trigger joints,
        ``E_psi0`` (J, the energy tank's budget ``umvic.E_psi0``), ...
    """
    lim = (params.get("safety") or {}).get("torque_limit")
    tau = [float(a) if not lim else float(min(a, b)) for a, b in zip(tau_max, lim or tau_max)]
    trigger = params.get("trigger") or {}
    E_psi0 = (params.get("umvic") or {}).get("E_psi0", PARAMS["umvic.E_psi0"].default)
    return {
        "experiment": exp.name, "world": exp.world, "world_hash": world_hash(exp.world),
        "world_overrides": exp.world_overrides, "controller": params.get("controller"),
        "mode": exp.mode, "seed": exp.seed, "duration_s": exp.duration, "joints": list(params["joints"]),
        "tau_max": tau, "controller_node": CONTROLLER_NODE,
        "trigger_joints": list(trigger.get("joints") or []) if trigger.get("enabled", True) else [],
        "E_psi0": float(E_psi0), "description": exp.description, **extra,
    }
