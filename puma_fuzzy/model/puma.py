"""Loading the paper's Puma 600: the committed URDF, or one generated from changed parameters.

The generic :class:`~puma_fuzzy.model.robot.Robot` knows nothing of the Puma; this module joins
it to the generator in :mod:`~puma_fuzzy.model.puma600`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .puma600 import make_parameters, puma600_urdf
from .robot import Robot, build_checked_model, robot_from_file, urdf_friction, urdf_limits
from .urdf_check import check_urdf_text

__all__ = ["PUMA_URDF", "load_puma"]

_PACKAGE_DIR = Path(__file__).resolve().parents[1]


def _puma_urdf_path() -> Path:
    installed = _PACKAGE_DIR / "urdf" / "puma600.urdf"  # wheel: force-included urdf/
    return installed if installed.is_file() else _PACKAGE_DIR.parent / "urdf" / "puma600.urdf"


#: Path of the committed Puma 600 URDF (inside the installed package, else the source tree).
PUMA_URDF: Path = _puma_urdf_path()


def load_puma(
    *,
    friction_model: str = "sign",
    friction_velocity_scale: float = 0.01,
    **overrides: Any,
) -> Robot:
    """Load the paper's three-joint Puma 600 (Table I + documented choices, docs/model.md).

    Args:
        friction_model: "sign" or "tanh", as for :class:`Robot`.
        friction_velocity_scale: v_s of the tanh model, rad/s.
        **overrides: fields of :class:`~puma_fuzzy.puma600.Puma600Parameters`, e.g.
            ``m3=10.0`` or ``armature=True`` (adds the reflected motor inertia Jm G^2 to
            Pinocchio's ``model.armature``). Without overrides the committed
            :data:`PUMA_URDF` is loaded; with overrides the URDF text is generated in memory.

    Raises:
        UnknownParameterError (ModelError and TypeError): an override names no field.
        ModelError: an override makes the model impossible (e.g. m2 <= 0).

    """
    options: dict[str, Any] = {
        "friction_model": friction_model,
        "friction_velocity_scale": friction_velocity_scale,
    }
    params = make_parameters(**overrides)
    if not overrides:
        robot = robot_from_file(PUMA_URDF, **options)
        robot.parameters = params
        return robot
    text = puma600_urdf(params)
    source = "generated puma600 URDF"
    summary = check_urdf_text(text, source=source)
    model = build_checked_model(summary, source, text=text)
    if params.armature:
        model.armature[:] = np.asarray(params.motor_inertia)
    visual = pin.buildGeomFromUrdfString(model, text, pin.GeometryType.VISUAL)
    collision = pin.buildGeomFromUrdfString(model, text, pin.GeometryType.COLLISION)
    fv, fc = urdf_friction(model, summary)
    return Robot(
        model,
        visual,
        collision,
        name=params.name,
        viscous_friction=fv,
        coulomb_friction=fc,
        end_effector_frame="end_effector",
        parameters=params,
        **urdf_limits(model, summary),
        **options,
    )
