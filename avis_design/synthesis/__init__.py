"""Controller synthesis for active vibration isolation: H-infinity tools.

Modules
-------
norms      : ``hinf_norm`` (our own Hamiltonian / level-set iteration) and
             ``is_stable``.
lmi        : cvxpy + CLARABEL semidefinite programs -- bounded real lemma
             (``hinf_norm_lmi``) and the Gahinet-Apkarian output-feedback
             LMIs (``hinf_synthesis_lmi_gamma``); independent cross-checks.
hinfinity  : ``hinfsyn`` (Glover-Doyle Riccati formulas with our own gamma
             bisection and verification; scipy Schur for the AREs) and
             ``hinf_state_feedback``.
weights    : ``makeweight`` (MATLAB semantics), ``check_weight`` and the S/KS/T
             generalized plant ``mixsyn_plant``.
plants     : ``generalized_plant`` / ``avis_plant`` from a rig's state space with named
             signals (python-control ``interconnect``).
examples   : textbook plants and a seeded random generalized-plant generator.

Every public function checks its arguments on entry (:mod:`avis_design.validate`); a bad
one raises a project error naming it: :class:`SynthesisInputError` (hinfinity, lmi),
:class:`WeightError` (weights), :class:`PlantError` (plants), ``InputError`` (norms) --
all subclasses of :class:`avis_design.validate.InputError` and of ``ValueError``.
"""

from .hinfinity import (HinfResult, StateFeedbackResult, SynthesisError, SynthesisInputError,
                        hinf_state_feedback, hinfsyn, lft_lower)
from .lmi import LMIError, hinf_norm_lmi, hinf_synthesis_lmi_gamma
from .norms import hinf_norm, is_stable
from .plants import GeneralizedPlant, RankError, SignalNameError, avis_plant, generalized_plant
from .weights import WeightError, check_weight, makeweight, mixsyn_plant

__all__ = [
    "HinfResult", "StateFeedbackResult", "SynthesisError", "SynthesisInputError", "hinf_state_feedback", "hinfsyn",
    "lft_lower", "LMIError", "hinf_norm_lmi", "hinf_synthesis_lmi_gamma", "hinf_norm",
    "is_stable", "WeightError", "check_weight", "makeweight", "mixsyn_plant",
    "GeneralizedPlant", "RankError", "SignalNameError", "avis_plant", "generalized_plant",
]
