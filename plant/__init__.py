"""exorehab plant layer: robot models, the simulated plant and the patient's arm.

Imports nothing from the rest of the project. Public API::

    robot = load_robot("ets-marse", patient=None)      # or "two-link-seed-printed",
                                                       #    "two-link-seed-consistent"
    plant = SimulatedPlant(robot, SimConfig(), patient=PatientProfile(1.75, 75))
    plant.configure(); plant.activate()
    plant.write(JointCommand(tau)); state = plant.read()
"""

from __future__ import annotations

from .disturbances import NaNSensor, Pulse, Push, Sinusoid, StaleSensor, Step
from .errors import IKError, InvalidParameter, LifecycleError, PlantError, UnknownRobot
from .human import (
    ExerciseFollowing,
    HumanArm,
    IsometricEffort,
    PatientProfile,
    RelaxedPatient,
    TherapistHand,
    TissueParams,
    VoluntaryMotion,
    VoluntaryParams,
    human_loads,
    winter_segments,
)
from .params import DEFAULT_ETS_MARSE, DEFAULT_TWO_LINK, EtsMarseParams, TwoLinkParams, param_tags
from .robot import BodyLoad, Robot, TwoLinkClosedForm
from .sim import STOP_TOLERANCE_RAD, SimConfig, SimulatedPlant
from .types import JointCommand, JointState, Lifecycle, Plant
from .urdf import MODELS_DIR, ets_marse_urdf, two_link_urdf

__all__ = [
    "DEFAULT_ETS_MARSE",
    "DEFAULT_TWO_LINK",
    "MODELS_DIR",
    "ROBOT_NAMES",
    "STOP_TOLERANCE_RAD",
    "BodyLoad",
    "EtsMarseParams",
    "ExerciseFollowing",
    "HumanArm",
    "IKError",
    "InvalidParameter",
    "IsometricEffort",
    "JointCommand",
    "JointState",
    "Lifecycle",
    "LifecycleError",
    "NaNSensor",
    "PatientProfile",
    "Plant",
    "PlantError",
    "Pulse",
    "Push",
    "RelaxedPatient",
    "Robot",
    "SimConfig",
    "SimulatedPlant",
    "Sinusoid",
    "StaleSensor",
    "Step",
    "TherapistHand",
    "TissueParams",
    "TwoLinkClosedForm",
    "TwoLinkParams",
    "UnknownRobot",
    "VoluntaryMotion",
    "VoluntaryParams",
    "ets_marse_urdf",
    "human_loads",
    "load_robot",
    "param_tags",
    "two_link_urdf",
    "winter_segments",
]

ROBOT_NAMES = ("ets-marse", "two-link-seed-printed", "two-link-seed-consistent")


def load_robot(
    name: str,
    patient: PatientProfile | None = None,
    params: EtsMarseParams | TwoLinkParams | None = None,
) -> Robot:
    """Build a robot by name.

    - ``"ets-marse"``: the 7-DoF exoskeleton; with ``patient``, ``d_e``/``d_w`` are
      fitted to the patient's given segment lengths (inside the device range).
    - ``"two-link-seed-printed"``: eq 48 exactly as printed, closed form.
    - ``"two-link-seed-consistent"``: the corrected arm, Pinocchio on its URDF (the
      closed form is ``TwoLinkClosedForm(params, printed=False)``).

    The robot never contains the patient's arm: that belongs to the plant.
    """
    if name == "ets-marse":
        p = params if isinstance(params, EtsMarseParams) else DEFAULT_ETS_MARSE
        if patient is not None:
            p = p.fitted(patient.upper_arm_m, patient.forearm_m)
        urdf = ets_marse_urdf(p) if (p != DEFAULT_ETS_MARSE) else _default_urdf("ets_marse.urdf", p)
        return Robot(
            name,
            urdf,
            viscous=p.viscous,
            coulomb=p.coulomb,
            coulomb_v0=p.coulomb_v0,
            extra_meta={"params": p},
        )
    if name in ("two-link-seed-printed", "two-link-seed-consistent"):
        tp = params if isinstance(params, TwoLinkParams) else DEFAULT_TWO_LINK
        urdf = two_link_urdf(tp)
        cf = TwoLinkClosedForm(tp, printed=True) if name.endswith("printed") else None
        return Robot(name, urdf, closed_form=cf, extra_meta={"params": tp})
    raise UnknownRobot(f"unknown robot {name!r}; choose one of {', '.join(ROBOT_NAMES)}")


def _default_urdf(filename: str, p: EtsMarseParams) -> str:
    """The shipped file (one description on disk), falling back to emitting it."""
    path = MODELS_DIR / filename
    return path.read_text() if path.exists() else ets_marse_urdf(p)
