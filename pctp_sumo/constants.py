"""Constants shared by several stages: the step rate, AV2's history, the headline metrics, the splits
and the on-disk layout.

Everything here is a fact of the Argoverse 2 motion-forecasting format or of pctp-sumo's own folders;
modules import it from here rather than defining their own copy (``tests/test_constants.py`` checks).
"""

from __future__ import annotations

from typing import Final

# AV2 motion forecasting samples every track at 10 Hz.
STEP_HZ: Final = 10
STEP_NS: Final = 1_000_000_000 // STEP_HZ
STEP_S: Final = 1.0 / STEP_HZ  # SUMO's --step-length, so one simulation step is one AV2 step

# AV2's scenarios: 50 observed steps (5 s) and 60 future steps (6 s) to predict.
AV2_HISTORY_STEPS: Final = 50
AV2_FUTURE_STEPS: Final = 60

# The headline metrics (K = 6 modes; metres, MR a share), in the order tables show them, and the one
# that picks a run's best checkpoint on val and leads the paired analysis.
HEADLINE_METRICS: Final = ("minADE_6", "minFDE_6", "brier_minFDE_6", "MR_6")
SELECTION_METRIC: Final = "brier_minFDE_6"

# The horizons (seconds) at which the manifest labels the focal behaviour and the datasheet tallies
# it: AV2's 6 s and the longer horizons of the horizon study.
BEHAVIOUR_HORIZONS_S: Final = (3, 6, 9, 12)

# Dataset splits, in plan order (generation seeds runs by the split's index, so the order is fixed;
# ``dev``, the split for design choices, came last so that the others kept their seeds).
SPLITS: Final = ("train", "val", "test", "dev")

# A window longer than this (history + future, or a stride) is refused: 6000 steps are 10 minutes,
# fifty times AV2's 11 s scenarios, and the recorded states of a run grow with the window length.
MAX_WINDOW_STEPS: Final = 6000

# A run that would simulate more than a day of traffic is refused: its recorded states are kept in
# memory, so a typo in a count or a duration would otherwise grow memory until the process is killed.
MAX_RUN_SIMULATED_S: Final = 86_400.0

# Seeds (recipes, training, sweeps, --seed) are whole numbers in [0, MAX_SEED]: NumPy's SeedSequence
# takes no negative number, and 32 bits are what every generator seeded from them keeps.
MAX_SEED = 2**32 - 1

# A dataset of more scenarios than this (eight times AV2's 250,000) is refused before it is planned:
# the plan holds one task per run in memory, so a typo in a count would otherwise fill it.
MAX_SCENARIOS = 2_000_000

# Worker processes (generate --workers, a sweep's workers, train's data and cache workers) above this
# are refused: each is a process of its own.
MAX_WORKERS = 1024

# Dataset layout: <data>/<split>/<scenario_id>/{SCENARIO_FILE, MAP_FILE}, plus the manifest.
MANIFEST_FILE: Final = "manifest.parquet"
DATASET_INFO_FILE: Final = "dataset.json"


def scenario_file(scenario_id: str) -> str:
    return f"scenario_{scenario_id}.parquet"


def map_file(scenario_id: str) -> str:
    return f"log_map_archive_{scenario_id}.json"


# Run folder layout (written by ``pctp-sumo train``).
RUN_CONFIG_FILE: Final = "config.json"
CHECKPOINT_DIR: Final = "checkpoints"
LAST_CHECKPOINT: Final = "last.pt"
BEST_CHECKPOINT: Final = "best.pt"
RUN_LOG_FILE: Final = "log.csv"  # one row per epoch
TRAIN_LOG_FILE: Final = "train.log"  # the run's text log
TENSORBOARD_DIR: Final = "tensorboard"

# What ``pctp-sumo eval`` writes into a run (``RUN/EVAL_DIR/<split>/``) and what marks a sweep cell
# done (``<cell>/METRICS_FILE``, beside its training run in ``<cell>/CELL_RUN_DIR``).
EVAL_DIR: Final = "eval"
METRICS_FILE: Final = "metrics.json"
CELL_RUN_DIR: Final = "run"
# A sweep cell's per-agent metrics (written by the sweep, read by the report's paired analysis).
CELL_ROWS_FILE: Final = "rows.parquet"
# Each sweep invocation's wall time, in the sweep's runs folder.
SWEEP_LOG_FILE: Final = "sweep_log.json"
