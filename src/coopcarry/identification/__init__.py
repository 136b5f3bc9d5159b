"""Identification of a human arm's impedance m ẍ + c ẋ + k x = f (paper eqs. 9-11).

Pure NumPy/SciPy: regressors in the paper's ARX form and the physical form, recursive
estimators with MATLAB ``rarx`` semantics, batch least squares, an ensemble estimator across
repeated trials and a fit of the paper's "proposed model" (decaying damping and stiffness).
"""

from .batch import BatchResult as BatchResult
from .batch import batch_least_squares as batch_least_squares
from .ensemble import EnsembleResult as EnsembleResult
from .ensemble import ensemble_from_aligned as ensemble_from_aligned
from .ensemble import ensemble_least_squares as ensemble_least_squares
from .errors import IdentificationError as IdentificationError
from .parametric import PARAMETER_NAMES as PARAMETER_NAMES
from .parametric import ImpedanceSchedule as ImpedanceSchedule
from .parametric import ProposedModelFit as ProposedModelFit
from .parametric import fit_proposed_model as fit_proposed_model
from .parametric import fit_proposed_model_aligned as fit_proposed_model_aligned
from .recursive import ESTIMATORS as ESTIMATORS
from .recursive import ForgettingFactor as ForgettingFactor
from .recursive import KalmanFilter as KalmanFilter
from .recursive import NormalisedGradient as NormalisedGradient
from .recursive import RecursiveEstimator as RecursiveEstimator
from .recursive import RecursiveResult as RecursiveResult
from .recursive import UnnormalisedGradient as UnnormalisedGradient
from .recursive import make_estimator as make_estimator
from .recursive import running_condition as running_condition
from .regressor import RegressorData as RegressorData
from .regressor import arx_to_physical as arx_to_physical
from .regressor import arx_to_physical_matrix as arx_to_physical_matrix
from .regressor import central_derivatives as central_derivatives
from .regressor import lowpass as lowpass
from .regressor import paper_regressor as paper_regressor
from .regressor import physical_regressor as physical_regressor
from .regressor import physical_to_arx as physical_to_arx
from .regressor import sample_time as sample_time
from .trials import AlignedTrials as AlignedTrials
from .trials import Trial as Trial
from .trials import align_trials as align_trials
from .trials import detect_onset as detect_onset
