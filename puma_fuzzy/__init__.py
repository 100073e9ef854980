"""puma_fuzzy: a Pinocchio-based URDF control toolkit.

Computed torque control (CTC) with fuzzy gain scheduling, after "Computed Torque
Control of a Puma 600 Robot by Using Fuzzy Logic". Dynamics terms M(q), C(q, v) v,
G(q) come from Pinocchio (RNEA, CRBA, ABA); friction F(v) is the toolkit's own.

Data flows one way (docs/ARCHITECTURE.md): URDF -> Robot -> fuzzy scheduler ->
controller -> simulate -> SimulationResult -> metrics, plots, viewer. Plots live in
``puma_fuzzy.plotting`` (imported on demand: matplotlib is slow to import); meshcat is
imported only when a viewer is made.
"""

from __future__ import annotations

from typing import Any

from . import _compat, contracts, control, errors, fuzzy, model, results, sim, studies, viz
from .control.base import Controller, GainScheduler
from .control.controllers import (
    ComputedTorqueController,
    PDGravityController,
    classical_ctc,
    fuzzy_ctc,
    max_gain_ctc,
    pd_gravity,
)
from .control.ramp_scheduler import RampScheduler
from .control.scheduler import FuzzyGainScheduler, paper_scheduler, zhao_scheduler
from .control.sliding_mode import SlidingModeController, sliding_mode_ctc
from .control.stacked import StackedController
from .errors import (
    ConfigurationError,
    DivergenceError,
    FuzzyError,
    InputError,
    MissingDependencyError,
    ModelError,
    PumaFuzzyError,
    UnsupportedJointError,
    ViewerError,
    WorkersLost,
)
from .fuzzy import FuzzySystem, FuzzyVariable, Rule, paper_fis, zhao_fis
from .model.batch_dynamics import BatchDynamics, stack_models
from .model.puma import PUMA_URDF, load_puma
from .model.puma600 import Puma600Parameters, UnknownParameterError, puma600_urdf
from .model.robot import Robot, load_robot
from .results.batch_result import BatchInterrupted, BatchResult, SimulationInterrupted
from .results.metrics import Metrics, compute_metrics
from .results.result import SimulationResult
from .sim.batch import simulate_batch
from .sim.disturbances import (
    CallableDisturbance,
    MeasurementNoise,
    SinusoidDisturbance,
    StepDisturbance,
)
from .sim.measurement import Sensor
from .sim.scenarios import SCENARIOS, Scenario, get_scenario
from .sim.simulate import simulate
from .sim.stages import LawStage, gain_stage, law_stage
from .sim.trajectory import (
    CallableTrajectory,
    PaperTrajectory,
    QuinticTrajectory,
    SinusoidTrajectory,
)
from .studies.compare import CONTROLLERS, Comparison, compare
from .studies.conditions import Conditions
from .studies.cost import Cost
from .studies.families import (
    Family,
    FixedGains,
    FuzzyFamily,
    Param,
    RampFamily,
    SlidingModeFamily,
)
from .studies.monte_carlo import MonteCarloResult, monte_carlo
from .studies.tune import Evaluation, TuningInterrupted, TuningResult, evaluate, tune
from .studies.uncertainty import (
    Fixed,
    LogNormal,
    Normal,
    ParameterTable,
    PlantUncertainty,
    TruncatedNormal,
    Uniform,
)
from .viz.batch_plots import plot_error_envelope, plot_metric_distributions
from .viz.viewer import Viewer, animate, export_html, show

_compat.install()


def __getattr__(name: str) -> Any:
    """Old module attributes of 0.1 (``pf.batch``, ...) with a warning; ``pf.explore``."""
    if name in _compat.MOVED:
        return _compat.module_attribute(name)
    if name == "explore":  # the notebook gain explorer: ipywidgets, imported on first use
        from .viz.explorer import explore

        return explore
    raise AttributeError(f"module 'puma_fuzzy' has no attribute {name!r}")


__version__ = "0.2.0"

__all__ = [
    "LawStage",
    "gain_stage",
    "law_stage",
    # errors
    "ConfigurationError",
    "DivergenceError",
    "FuzzyError",
    "InputError",
    "MissingDependencyError",
    "ModelError",
    "UnsupportedJointError",
    "WorkersLost",
    "PumaFuzzyError",
    "ViewerError",
    "errors",
    # subpackages, in the order data flows
    "model",
    "fuzzy",
    "control",
    "sim",
    "results",
    "studies",
    "viz",
    # robot model
    "PUMA_URDF",
    "Puma600Parameters",
    "Robot",
    "UnknownParameterError",
    "load_puma",
    "load_robot",
    "puma600_urdf",
    # fuzzy engine and gain schedulers
    "FuzzyGainScheduler",
    "FuzzySystem",
    "FuzzyVariable",
    "Rule",
    "fuzzy",
    "paper_fis",
    "paper_scheduler",
    "zhao_fis",
    "zhao_scheduler",
    # closed-loop simulation, controllers, scenarios, comparison
    "CONTROLLERS",
    "CallableDisturbance",
    "Controller",
    "GainScheduler",
    "SimulationInterrupted",
    "contracts",
    "CallableTrajectory",
    "Comparison",
    "ComputedTorqueController",
    "MeasurementNoise",
    "Metrics",
    "Sensor",
    "SinusoidTrajectory",
    "SlidingModeController",
    "SlidingModeFamily",
    "PDGravityController",
    "PaperTrajectory",
    "QuinticTrajectory",
    "SCENARIOS",
    "Scenario",
    "SimulationResult",
    "SinusoidDisturbance",
    "StepDisturbance",
    "classical_ctc",
    "compare",
    "compute_metrics",
    "fuzzy_ctc",
    "get_scenario",
    "max_gain_ctc",
    "pd_gravity",
    "simulate",
    "sliding_mode_ctc",
    # meshcat viewer
    "Viewer",
    "animate",
    "export_html",
    "show",
    # batch simulation and Monte Carlo
    "BatchDynamics",
    "BatchInterrupted",
    "BatchResult",
    "Fixed",
    "LogNormal",
    "MonteCarloResult",
    "Normal",
    "ParameterTable",
    "PlantUncertainty",
    "TruncatedNormal",
    "Uniform",
    "monte_carlo",
    "plot_error_envelope",
    # tuning controller families (the extra [tune])
    "Conditions",
    "Cost",
    "Evaluation",
    "Family",
    "FixedGains",
    "FuzzyFamily",
    "Param",
    "RampFamily",
    "RampScheduler",
    "StackedController",
    "TuningInterrupted",
    "TuningResult",
    "evaluate",
    "tune",
    "plot_metric_distributions",
    "simulate_batch",
    "stack_models",
]
