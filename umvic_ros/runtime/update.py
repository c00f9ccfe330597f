"""A runtime parameter update of a control loop (``ControlLoop.try_update``).

    reason = apply_update(loop, {"gains.K_PJ": [...]})   # None: applied; else why it was refused

The loader validates the whole configuration after the change (``params.update.updated``);
nothing is applied before it passes. Outside RUN, or when ``umvic.p_d*`` changes (p_d cannot
change in place), a new law is built; gain changes go to the running law as targets (decreases
abrupt, increases ramped); a ``trigger.*`` change rebuilds the trigger (its event count kept)
and hands its contact set, or the nominal value of a gain it leaves out, to the law.
"""

from __future__ import annotations

from typing import Any, Mapping

from umvic_ros.control.factory import make_controller
from umvic_ros.control.trigger import ContactTrigger
from umvic_ros.params.update import changed_gains, updated
from umvic_ros.runtime.safety import RUN


def apply_update(lp, changes: Mapping[str, Any]) -> str | None:
    """Validate ``changes`` (flat names, per-joint arrays in ``joints`` order) and apply them to
    ``lp`` (a ``runtime.loop.ControlLoop``; the caller holds its lock). Returns the reason of a
    refusal, or None when applied."""
    try:
        cfg = updated(lp.cfg, changes)
    except (ValueError, KeyError, TypeError) as e:
        return str(e)
    old = lp.cfg
    p_d_changed = any(k.startswith("umvic.p_d") for k in changes)
    if lp.state != RUN or p_d_changed:  # a new law (p_d cannot change in place)
        try:
            ctrl = make_controller(cfg.controller, lp.model, cfg)
        except (ValueError, KeyError) as e:
            return str(e)
    lp._configure(cfg)
    if lp.state != RUN:  # not running: the next (re)start uses the new controller
        lp.controller = ctrl
    trig_changed = any(k.startswith("trigger.") for k in changes)
    if trig_changed:
        events = lp.trigger.events
        lp.trigger = ContactTrigger(cfg.trigger, lp.model.joint_names, lp._nominal_gains())
        lp.trigger.events = events
    else:
        lp.trigger.set_nominal(lp._nominal_gains())
    targets = changed_gains(old, cfg)
    contact = lp.trigger.targets()
    if trig_changed:  # a gain the new contact set leaves out goes back to nominal
        targets = {**lp._nominal_gains(), **contact}
    elif any(k in targets for k in contact):
        targets.update(contact)
    if targets:
        try:
            lp._apply_gain_targets(targets)
        except (ValueError, KeyError) as e:  # the controller's own gain rules
            return str(e)
    if p_d_changed and lp.state == RUN:  # restart the new law at the last valid state
        if lp.last_valid is not None and lp.t_prev is not None:
            ctrl.reset(lp.t_prev, lp.last_valid)
        lp.controller = ctrl
    return None
