"""Named contact models: which physical effects the slot scene adds to rigid Coulomb contact.

contact-physics-findings.md shows that a rigid peg in a rigid 0.25 mm slot does not reproduce the
thesis: what the real set-up has and the plain model lacks is compliance of the grip and of the
3D-printed parts, stick-slip friction, and a filtered force estimate. A contact model is a named
set of "slot" scene options; the physical values and their justification live with the scene,
in ``cabinet_emulator.scenes.CONTACT_MODELS`` (the single place to extend: a model added there
is available here, with --contact NAME, unchanged). This module adds a one-line description per
model for the CLI and the report, and checks that the emulator implements every option a model
uses: the scene builder takes ``**options`` and would silently ignore an unknown name, running a
"compliant" study on a rigid scene.

The force-estimate filter is a property of the robot's sensing, not of the contact, and an
Emulator option (``sensor_filter``, a first-order time constant in s): it is the separate
``--sensor-filter`` of the CLI, combinable with every contact model.

Scene options used (cabinet_emulator/scenes.py SLOT_DEFAULTS): grip_stiffness (None = rigid grip,
else kx, ky, kz [N/m], ka, kb, kc [Nm/rad]), grip_damping, grip_mass, friction (kinetic μ),
static_friction (μ_s; None = no stick-slip), stribeck_velocity, part_time_constant (slot contact
time constant [s]; 0.002 = rigid); the run-to-run variability (variability.py) also draws gap,
friction and the part's seat_offset / seat_tilt in the grip per run.
"""

from __future__ import annotations

import inspect
import json
import math
from dataclasses import dataclass, field
from typing import Dict, Mapping, Tuple

__all__ = ["ContactModel", "CONTACT_MODELS", "UnsupportedContactModel", "resolve", "supported_options", "jsonable"]


class UnsupportedContactModel(RuntimeError):
    """The emulator does not implement an option a contact model (or the sensor filter) needs."""


@dataclass(frozen=True)
class ContactModel:
    name: str
    description: str
    scene_options: Mapping[str, object] = field(default_factory=dict)


DESCRIPTIONS = {
    "rigid": "rigid peg on a rigid grip, rigid slot, one Coulomb coefficient (the scene's defaults)",
    "grip": "the peg on a compliant stem (a printed part clamped at the flange)",
    "friction": "stick-slip friction: static above kinetic, blended over the Stribeck velocity",
    "grip+friction": "compliant grip and stick-slip friction",
    "part": "softer slot contact (surface compliance of printed walls)",
    "all": "compliant grip, stick-slip friction and soft part contact",
}


def _models() -> Dict[str, ContactModel]:
    try:
        from cabinet_emulator.scenes import CONTACT_MODELS as SCENE_MODELS
    except ImportError:             # an emulator without named models: the rigid scene only
        SCENE_MODELS = {"rigid": {}}
    return {name: ContactModel(name, DESCRIPTIONS.get(name, ", ".join(f"{k}={v}" for k, v in options.items())),
                               dict(options))
            for name, options in SCENE_MODELS.items()}


CONTACT_MODELS: Dict[str, ContactModel] = _models()


def supported_options() -> Tuple[Dict[str, object], set]:
    """(the slot scene's options with their defaults, the Emulator's keyword options) as the
    installed emulator implements them."""
    from cabinet_emulator.emulator import Emulator
    from cabinet_emulator.scenes import SLOT_DEFAULTS

    emulator = set(inspect.signature(Emulator.__init__).parameters) - {"self"}
    return dict(SLOT_DEFAULTS), emulator


def resolve(name: str, sensor_filter: float = 0.0) -> Tuple[dict, dict, dict]:
    """(scene options, Emulator options, the effective scene configuration) of a named model.

    The effective configuration is the scene's defaults overlaid with the model's options, so a
    change of a default changes the study's setup fingerprint (and resume refuses to mix them)."""
    if name not in CONTACT_MODELS:
        raise KeyError(f"unknown contact model {name!r}; known: {', '.join(CONTACT_MODELS)}")
    model = CONTACT_MODELS[name]
    scene_defaults, emulator_keywords = supported_options()
    missing = [k for k in model.scene_options if k not in scene_defaults]
    emulator = {}
    if sensor_filter:
        if "sensor_filter" not in emulator_keywords:
            missing.append("sensor_filter (Emulator)")
        emulator["sensor_filter"] = float(sensor_filter)
    if missing:
        raise UnsupportedContactModel(
            f"contact model {name!r} needs {', '.join(missing)}, which this emulator does not implement")
    effective = {**scene_defaults, **model.scene_options}
    return dict(model.scene_options), emulator, jsonable(effective)


def jsonable(options: Mapping[str, object]) -> dict:
    def plain(value):
        if hasattr(value, "tolist"):
            value = value.tolist()
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        if isinstance(value, float) and not math.isfinite(value):
            return repr(value)          # "inf": JSON has no infinity
        return value
    return json.loads(json.dumps({k: plain(v) for k, v in options.items()}))
