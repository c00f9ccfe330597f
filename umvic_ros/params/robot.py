"""The arm the controller runs, from its parameters: URDF, SEA parameters and the joint list.

    model, where = robot_model(params)      # params: ``ros__parameters`` mapping (nested or flat)
    flat, note = over_base(shipped, given)  # config/umvic.yaml under the node's own parameters

Keys (schema.yaml, top level): ``robot_description`` (the URDF as text, e.g. what
robot_state_publisher is given), ``urdf_file`` (a URDF file), ``sea_params_file`` (K, D, J,
tau_max per joint in the format of config/sea_arm.yaml) and ``joints``. With none of the three
description keys set, the package's Baxter left arm (urdf/baxter_left_arm.urdf,
config/sea_arm.yaml). A URDF with more movable joints than ``joints`` (a whole-robot
description: both arms, head, grippers) is reduced to ``joints``, the others locked at 0
(``model.ArmModel``). The joints must be revolute or prismatic, the URDF's effort limits must
equal the SEA file's tau_max, and the SEA file must have every joint.

A file name that is not absolute is looked up relative to the working directory, then to the
package share (``urdf/...``, ``config/...``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import yaml

from umvic_ros.model import ArmModel
from umvic_ros.model.sea import DescriptionError
from umvic_ros.params.loader import flatten, unwrap
from umvic_ros.params.values import ConfigError
from umvic_ros.paths import share_dir

#: the description keys, in the order they are read
DESCRIPTION_KEYS = ("robot_description", "urdf_file", "sea_params_file")


def resolve_file(key: str, name: str) -> Path:
    """The file ``name`` of parameter ``key``: as given if absolute or found from the working
    directory, else under the package share. Raises ``ConfigError`` (key, the places tried)."""
    p = Path(name).expanduser()
    if p.is_file():
        return p
    tried = [str(p.resolve())]
    if not p.is_absolute():
        try:
            s = share_dir() / p
            if s.is_file():
                return s
            tried.append(str(s))
        except FileNotFoundError:
            pass
    raise ConfigError(f"{key}: no file {name!r} (tried {tried})")


def robot_model(params: Mapping) -> tuple[ArmModel, str]:
    """The ``ArmModel`` the parameters describe (module docstring) and a one-line account of
    where it came from (for the node's start-up log).

    Raises:
        ConfigError: the message names the key: both ``robot_description`` and ``urdf_file``
            given, a file not found, a URDF that does not parse, a joint the URDF lacks, SEA
            parameters missing or inconsistent with the URDF.
    """
    flat = flatten(unwrap(params))
    desc, ufile, sfile = (flat.get(k) or "" for k in DESCRIPTION_KEYS)
    for k, v in zip(DESCRIPTION_KEYS, (desc, ufile, sfile)):
        if not isinstance(v, str):
            raise ConfigError(f"{k}: expected a string, got {type(v).__name__}")
    if desc and ufile:
        raise ConfigError("robot_description, urdf_file: give one of them (robot_description is the URDF text, "
                          "urdf_file a path)")
    if not (desc or ufile or sfile):
        model = _build("robot_description", lambda: ArmModel())
        return model, f"{model.urdf_path.name} and config/sea_arm.yaml (the package's Baxter left arm)"
    joints = flat.get("joints")
    joints = tuple(joints) if isinstance(joints, (list, tuple)) and joints else None
    sea = resolve_file("sea_params_file", sfile) if sfile else None
    if desc:
        key, src = "robot_description", f"robot_description ({len(desc)} characters)"
        make = lambda: ArmModel(sea=sea, urdf_string=desc, tip_frame="", joints=joints)  # noqa: E731
    else:
        key = "urdf_file"
        path = resolve_file(key, ufile) if ufile else None
        src = str(path) if path else "the package's urdf/baxter_left_arm.urdf"
        make = lambda: ArmModel(path, sea=sea, tip_frame="" if path else "left_hand", joints=joints)  # noqa: E731
    model = _build(key, make)
    return model, f"{src} with SEA parameters from {sea or 'config/sea_arm.yaml'}"


def over_base(base: Mapping, given: Mapping) -> tuple[dict, str]:
    """The flat parameter set a node validates: ``given`` (the parameter file and ``-p``) over
    ``base`` (config/umvic.yaml, the shipped values for its ``joints``). The base applies only
    to an arm with the same joints: when ``given`` names other ``joints`` it is left out (its
    gains, trajectory and trigger are per joint of Baxter's arm). Returns (flat set, a note for
    the log, "" when the base applied)."""
    flat_base, flat = flatten(unwrap(base)), flatten(unwrap(given))
    bj, gj = flat_base.get("joints"), flat.get("joints")
    if isinstance(gj, (list, tuple)) and isinstance(bj, (list, tuple)) and sorted(map(str, gj)) != sorted(bj):
        return flat, (f"the shipped config/umvic.yaml is for the joints {list(bj)}: not used under this arm's "
                      f"parameters (joints {list(gj)})")
    return {**flat_base, **flat}, ""


def _build(key: str, make) -> ArmModel:
    try:
        return make()
    except DescriptionError as e:
        raise ConfigError(f"{key}: {e}") from None
    except (OSError, ValueError, RuntimeError, yaml.YAMLError) as e:  # pinocchio's URDF parser, YAML, files
        raise ConfigError(f"{key}: cannot build the arm: {type(e).__name__}: {e}") from None


__all__ = ["DESCRIPTION_KEYS", "over_base", "resolve_file", "robot_model"]
