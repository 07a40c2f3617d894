"""The ``generate`` stage, above both halves it joins: ``recipe`` (what a dataset is), ``plan`` (which
runs, resume), ``job`` (one run: simulate with ``pctp_sumo.sim``, cut and write with
``pctp_sumo.scenarios``) and ``pool`` (where runs execute). ``sim`` and ``scenarios`` never import it,
and ``sim`` reaches ``scenarios`` only for the record it fills (``scenarios.record.RunRecord``) and AV2's
types.
"""

from pctp_sumo.generation.plan import generate, plan_runs, run_seed

__all__ = ["generate", "plan_runs", "run_seed"]
