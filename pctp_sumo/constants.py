"""Constants shared by several stages: the step rate, the splits and the on-disk layout.

Everything here is a fact of the Argoverse 2 motion-forecasting format or of pctp-sumo's own folders;
modules import it from here rather than defining their own copy.
"""

from __future__ import annotations

# AV2 motion forecasting samples every track at 10 Hz.
STEP_HZ = 10
STEP_NS = 1_000_000_000 // STEP_HZ
STEP_S = 1.0 / STEP_HZ  # SUMO's --step-length, so one simulation step is one AV2 step

# The horizons (seconds) at which the manifest labels the focal behaviour and the datasheet tallies
# it: AV2's 6 s and the longer horizons of the horizon study.
BEHAVIOUR_HORIZONS_S = (3, 6, 9, 12)

# Dataset splits, in plan order (generation seeds runs by the split's index, so the order is fixed).
SPLITS = ("train", "val", "test")

# A window longer than this (history + future, or a stride) is refused: 6000 steps are 10 minutes,
# fifty times AV2's 11 s scenarios, and the recorded states of a run grow with the window length.
MAX_WINDOW_STEPS = 6000

# A run that would simulate more than a day of traffic is refused: its recorded states are kept in
# memory, so a typo in a count or a duration would otherwise grow memory until the process is killed.
MAX_RUN_SIMULATED_S = 86_400.0

# Dataset layout: <data>/<split>/<scenario_id>/{SCENARIO_FILE, MAP_FILE}, plus the manifest.
MANIFEST_FILE = "manifest.parquet"
DATASET_INFO_FILE = "dataset.json"


def scenario_file(scenario_id: str) -> str:
    return f"scenario_{scenario_id}.parquet"


def map_file(scenario_id: str) -> str:
    return f"log_map_archive_{scenario_id}.json"


# Run folder layout (written by ``pctp-sumo train``).
RUN_CONFIG_FILE = "config.json"
CHECKPOINT_DIR = "checkpoints"
LAST_CHECKPOINT, BEST_CHECKPOINT = "last.pt", "best.pt"
RUN_LOG_FILE = "log.csv"

# A sweep cell's per-agent metrics (written by the sweep, read by the report's paired analysis).
CELL_ROWS_FILE = "rows.parquet"
