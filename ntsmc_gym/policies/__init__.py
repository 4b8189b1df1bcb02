"""Controller policies with Stable-Baselines3's predictor interface.

``make_policy(name, env, **params)`` builds one by name (:func:`available_policies`):
``"pd"`` PD + gravity, ``"ctc"`` computed torque, ``"smc"`` boundary-layer SMC, ``"ntsmc"``
NTSMC with ``sign`` switching, ``"ntsmc-sat"`` NTSMC with ``sat``, ``"nn-ntsmc"`` the
NN-NTSMC, ``"pid"`` PID + gravity with anti-windup, ``"sta"`` super-twisting SMC, ``"zero"``
zero torque (sanity row), ``"nn-off"`` the NN-NTSMC with its network disabled.
Each runs under ``stable_baselines3.common.evaluation.evaluate_policy``.
"""

from ._base import ControllerPolicy, sig
from .classical import (
    ComputedTorquePolicy,
    CTCConfig,
    PDGravityConfig,
    PDGravityPolicy,
    PIDGravityConfig,
    PIDGravityPolicy,
    ZeroConfig,
    ZeroTorquePolicy,
)
from .nn_ntsmc import NNNTSMCConfig, NNNTSMCPolicy
from .registry import POLICIES, available_policies, make_policy
from .sliding import (
    NTSMCConfig,
    NTSMCPolicy,
    SMCConfig,
    SMCPolicy,
    check_exponents,
    reaching_time_bound,
)
from .supertwisting import STAConfig, SuperTwistingPolicy, sta_condition, sta_gains

__all__ = [
    "POLICIES",
    "CTCConfig",
    "ComputedTorquePolicy",
    "ControllerPolicy",
    "NNNTSMCConfig",
    "NNNTSMCPolicy",
    "NTSMCConfig",
    "NTSMCPolicy",
    "PDGravityConfig",
    "PDGravityPolicy",
    "PIDGravityConfig",
    "PIDGravityPolicy",
    "SMCConfig",
    "SMCPolicy",
    "STAConfig",
    "SuperTwistingPolicy",
    "ZeroConfig",
    "ZeroTorquePolicy",
    "available_policies",
    "check_exponents",
    "make_policy",
    "reaching_time_bound",
    "sig",
    "sta_condition",
    "sta_gains",
]
