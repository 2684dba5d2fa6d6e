"""CI accuracy gate: a fixed small sweep judged by physics- and measurement-derived rules.

>>> from harness.gate import load_config, run_gate
>>> result = run_gate(load_config(), output="reports/gate")  # doctest: +SKIP
>>> result.exit_code, sorted(result.failed_rules())  # doctest: +SKIP
(0, [])

``shbench gate`` is the command-line face of :func:`run_gate`; the rules are
documented in :mod:`harness.gate.rules`, the limits and their derivations in
``configs/gate.toml``, other engines' SH conventions in
:mod:`harness.gate.external`, and the deliberately broken pipelines that
prove the gate can fail in :mod:`harness.gate.mutations`.
"""

from .config import DEFAULT_CONFIG, GateConfig, Lighting, from_dict, load_config
from .external import CONVENTIONS, ExternalCoefficients, from_ours, load_external, to_ours
from .mutations import GLOSSY_MUTATIONS, MUTATIONS, Mutation, applied
from .rules import FAIL, PASS, RULES, UNRESOLVED, Check
from .run import GateResult, run_gate

__all__ = ["CONVENTIONS", "DEFAULT_CONFIG", "FAIL", "GLOSSY_MUTATIONS", "MUTATIONS", "PASS", "RULES", "UNRESOLVED", "Check",
           "ExternalCoefficients", "GateConfig", "GateResult", "Lighting", "Mutation", "applied", "from_dict",
           "from_ours", "load_config", "load_external", "run_gate", "to_ours"]
