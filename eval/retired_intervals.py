"""Seed-level intervals for a report scored on the retired test split, from its committed
``results.csv`` alone (its checkpoints and per-agent rows no longer exist, so it cannot be re-scored).

Every cell of such a sweep scored the same focal agents, so the difference of two cells' per-seed
means is their per-seed paired gap. For each comparison of the report (PCTP against every other
method at each horizon; each schedule and ablation against its reference and QCNet-style) this
writes the per-seed gaps in % of B, their t-interval mean ± t(n − 1, 0.975) · sd / √n and the
minimum detectable effect at 80 % power (``pctp_sumo.metrics.intervals``) into
``seed_intervals.csv`` and ``seed_intervals.md``, and puts a note at the top of ``report.md``
saying which split the report was scored on (replacing an earlier note, so a rerun changes nothing).

    python eval/retired_intervals.py eval/reports/horizon_sweep eval/reports/horizon_sweep_3x
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from pctp_sumo.metrics.intervals import seed_interval

METRICS = ("brier_minFDE_6", "minFDE_6", "minADE_6", "MR_6")
NOTE_START, NOTE_END = "<!-- retired-split note -->", "<!-- /retired-split note -->"
NOTE = f"""{NOTE_START}
> **Scored on the retired test split.** This report's cells were scored on the earlier `long12s`
> test split: about 17 simulation runs of ~59 scenes each, windows 1 s apart (overlapping for 16 of
> their 17 s) and up to 6 focal agents per window. Its bootstrap intervals resample scenes as if
> they were independent and come out too narrow: in simulated null studies of that shape they
> exclude 0 in 41 % of studies with a run-level effect and 20 % with a seed-level one
> (`tests/test_interval_procedure.py`). The cells' checkpoints and per-agent rows no longer exist,
> so the report cannot be re-scored on the independent test split; its numbers stand as they were
> computed. Seed-level t-intervals and the minimum detectable effect, from the per-seed results
> below, are in [`seed_intervals.md`](seed_intervals.md) (`python eval/retired_intervals.py`); read
> a finding only where that interval excludes 0 too. The study trains the `small` preset without
> refinement for both decoders: the paper's "(no ref)" pair.
{NOTE_END}

"""


def _gaps(results: pd.DataFrame) -> pd.DataFrame:
    """A row per comparison × metric: per-seed gaps A − B in % of B at the full horizon."""
    full = results[np.isclose(results["cut_s"], results["horizon_s"])]
    cell = {(r.family, r.label, r.horizon_s, r.seed): r for r in full.itertuples()}
    methods = full[full["family"] == "methods"]
    pairs = []  # (comparison, a key, b key)
    for h in sorted(set(methods["horizon_s"])):
        for b in sorted(set(methods.loc[methods["horizon_s"] == h, "label"]) - {"pctp"}):
            pairs.append(("pctp vs baseline", ("methods", "pctp", h), ("methods", b, h)))
    for family, ref in (("schedules", "[1, 2, 6]"), ("ablations", "full")):
        fam = full[full["family"] == family]
        for (label, h), _ in fam.groupby(["label", "horizon_s"]):
            for b in ((family, ref, h), ("methods", "qcnet", h)):
                if b[1] != label:
                    pairs.append((family, (family, label, h), b))
    recs = []
    for comparison, a, b in pairs:
        seeds = sorted(s for (*k, s) in cell if tuple(k) == a and (*b, s) in cell)
        if not seeds:
            continue
        for m in METRICS:
            va = np.array([getattr(cell[(*a, s)], m) for s in seeds])
            vb = np.array([getattr(cell[(*b, s)], m) for s in seeds])
            with np.errstate(divide="ignore", invalid="ignore"):
                pct = np.where(vb != 0, 100.0 * (va - vb) / vb, np.nan)
            si = seed_interval(pct)
            recs.append(
                {
                    "comparison": comparison, "horizon_s": a[2], "a": a[1], "b": b[1], "metric": m,
                    "seeds": si.seeds, "per_seed_pct": " / ".join(f"{x:+.1f}" for x in pct),
                    "mean_pct": si.mean, "seed_low": si.low, "seed_high": si.high, "sd_pct": si.sd,
                    "mde_pct": si.mde,
                }
            )  # fmt: skip
    return pd.DataFrame.from_records(recs + _changes(recs))


def _changes(recs: list[dict]) -> list[dict]:
    """PCTP's gap to each baseline: its per-seed change (percentage points) from the shortest horizon
    to each longer one, seeds matched by number as the report's gap-change bootstrap matches them."""
    main = [r for r in recs if r["comparison"] == "pctp vs baseline"]
    out = []
    for r in main:
        near = min(x["horizon_s"] for x in main if x["b"] == r["b"])
        first = next(x for x in main if (x["b"], x["metric"], x["horizon_s"]) == (r["b"], r["metric"], near))
        if r["horizon_s"] == near or r["seeds"] != first["seeds"]:
            continue
        per = [float(v) for v in r["per_seed_pct"].split(" / ")]
        per0 = [float(v) for v in first["per_seed_pct"].split(" / ")]
        change = np.array(per) - np.array(per0)
        si = seed_interval(change)
        shown = " / ".join(f"{x:+.1f}" for x in change)
        stats = {"mean_pct": si.mean, "seed_low": si.low, "seed_high": si.high}
        stats |= {"sd_pct": si.sd, "mde_pct": si.mde}
        out.append(r | {"comparison": f"gap change from {near:g} s", "per_seed_pct": shown} | stats)
    return out


def _markdown(table: pd.DataFrame, title: str) -> str:
    lines = [
        f"# Seed-level intervals: {title}",
        "",
        "Scored on the retired test split (see the note in `report.md`). Per-seed gaps A − B in % of "
        "B (negative: A has the lower error) on the same focal agents at the full horizon, from "
        "`results.csv`; the 95 % t-interval over seeds, mean ± t(n − 1, 0.975) · sd / √n; MDE: the "
        "minimum detectable effect at 80 % power, (t(n − 1, 0.975) + t(n − 1, 0.80)) · sd / √n. "
        "Gap-change rows: the per-seed change of PCTP's gap (percentage points) from the shortest "
        "horizon to the row's, seeds matched by number. **Bold**: the t-interval excludes 0. Made by "
        "`python eval/retired_intervals.py`.",
        "",
        "| comparison | horizon | A | B | metric | per-seed gaps (%) | mean [95 % t-interval] | MDE |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in table.itertuples():
        ok = np.isfinite(r.seed_low)
        mark = "**" if ok and (r.seed_low > 0 or r.seed_high < 0) else ""
        ci = f"[{r.seed_low:+.1f}, {r.seed_high:+.1f}]" if ok else "[–]"
        mde = f"{r.mde_pct:.1f}" if np.isfinite(r.mde_pct) else "–"
        lines.append(
            f"| {r.comparison} | {r.horizon_s:g} s | {r.a} | {r.b} | {r.metric} | {r.per_seed_pct} | "
            f"{mark}{r.mean_pct:+.1f} {ci}{mark} | {mde} |"
        )
    return "\n".join(lines) + "\n"


def _with_note(report: str) -> str:
    if NOTE_START in report:
        head, rest = report.split(NOTE_START, 1)
        report = head + rest.split(NOTE_END, 1)[1].lstrip("\n")
    first, _, rest = report.partition("\n")
    return f"{first}\n\n{NOTE}{rest.lstrip(chr(10))}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("reports", nargs="+", type=Path, help="report folders holding results.csv")
    args = ap.parse_args(argv)
    for folder in args.reports:
        results, report = folder / "results.csv", folder / "report.md"
        if not results.is_file() or not report.is_file():
            print(f"{folder}: no results.csv and report.md", file=sys.stderr)
            return 2
        text = report.read_text()
        table = _gaps(pd.read_csv(results))
        table.to_csv(folder / "seed_intervals.csv", index=False, float_format="%.5f")
        title = text.partition("\n")[0].lstrip("# ")
        (folder / "seed_intervals.md").write_text(_markdown(table, title))
        report.write_text(_with_note(text))
        print(f"{folder}: {len(table)} rows -> seed_intervals.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
