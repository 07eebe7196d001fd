"""Success-rate tables with 95% Wilson intervals, and plots like the paper's Figs 19, 23 and 24."""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path

from swarmd.supervisor.records import CampaignStore
from swarmd.supervisor.stats import wilson_interval

TABLE_FIELDS = ("formation", "d1_m", "robots", "wind_mps", "plume", "trials", "successes", "rate", "ci_low", "ci_high")


def success_table(rows, confidence: float = 0.95) -> list[dict]:
    """Rows (plume, wind_mps, robots, formation, d1_spec, d1_m, success) -> one dict per
    configuration with trials, successes, rate and the Wilson interval; sorted for reading."""
    groups: dict[tuple, list[int]] = defaultdict(lambda: [0, 0])
    law_flag: dict[tuple, bool] = {}
    for r in rows:
        key = (r["plume"], float(r["wind_mps"]), int(r["robots"]), r["formation"], round(float(r["d1_m"]), 6))
        groups[key][0] += 1
        groups[key][1] += int(bool(r["success"]))
        law_flag[key] = law_flag.get(key, False) or r["d1_spec"] == "law"
    table = []
    for key in sorted(groups, key=lambda k: (k[0], k[1], k[2], k[3] != "line", k[3], k[4])):
        n, k = groups[key]
        lo, hi = wilson_interval(k, n, confidence)
        plume, wind, robots, formation, d1 = key
        table.append({
            "formation": formation, "d1_m": d1, "robots": robots, "wind_mps": wind, "plume": plume,
            "trials": n, "successes": k, "rate": k / n if n else None, "ci_low": lo, "ci_high": hi,
            "d1_is_law": law_flag[key],
        })
    return table


def table_json(table: list[dict]) -> str:
    return json.dumps([{f: row[f] for f in TABLE_FIELDS} for row in table], indent=2)


def table_markdown(table: list[dict]) -> str:
    lines = [
        "| plume | wind (m/s) | robots | formation | D1 (m) | trials | successes | rate | 95% CI |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        d1 = f"{r['d1_m']:.2f}" + (" (law)" if r["d1_is_law"] else "")
        rate = "-" if r["rate"] is None else f"{r['rate']:.2f}"
        lines.append(
            f"| {r['plume']} | {r['wind_mps']:g} | {r['robots']} | {r['formation']} | {d1} | {r['trials']} |"
            f" {r['successes']} | {rate} | [{r['ci_low']:.2f}, {r['ci_high']:.2f}] |"
        )
    return "\n".join(lines) + "\n"


def _plot_group(table: list[dict], title: str, out: Path, law_d1: float | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    formations = [f for f in ("line", "hyperball") if any(r["formation"] == f for r in table)]
    fig, axes = plt.subplots(1, len(formations), figsize=(5.2 * len(formations), 4.0), sharey=True, squeeze=False)
    if law_d1 is None:
        law_d1 = next((r["d1_m"] for r in table if r["d1_is_law"]), None)
    for ax, formation, letter in zip(axes[0], formations, "ABCD"):
        rows = sorted((r for r in table if r["formation"] == formation), key=lambda r: r["d1_m"])
        x = [r["d1_m"] for r in rows]
        y = [r["rate"] for r in rows]
        err = [[r["rate"] - r["ci_low"] for r in rows], [r["ci_high"] - r["rate"] for r in rows]]
        width = 0.6 * min((b - a for a, b in zip(x, x[1:])), default=0.4)
        colours = ["tab:orange" if r["d1_is_law"] else "tab:blue" for r in rows]
        ax.bar(x, y, width=width, color=colours, alpha=0.8, yerr=err, capsize=3, ecolor="0.2")
        for xi, r in zip(x, rows):
            ax.annotate(f"{r['successes']}/{r['trials']}", (xi, r["ci_high"]), textcoords="offset points",
                        xytext=(0, 3), ha="center", fontsize=7)
        if law_d1 is not None:
            ax.axvline(law_d1, color="tab:red", ls="--", lw=1, label=f"law D1 = {law_d1:.2f} m")
            ax.legend(loc="upper right", fontsize=8)
        ax.set_title(f"{letter}. {formation} formation", fontsize=10)
        ax.set_xlabel("D1, distance between neighbours (m)")
        ax.set_ylim(0, 1.1)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("success rate (95% Wilson CI)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_success(table: list[dict], out_dir: str | Path, prefix: str = "success", law=None) -> list[Path]:
    """One PNG per (plume, wind, robots): success rate vs D1, line (A) and hyperball (B), with the
    law's D1 at that wind (a SpacingLaw, eq 9 by default) marked by a dashed line."""
    if law is None:
        from swarmd.law import EQ9 as law
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in table:
        if r["rate"] is not None:
            groups[(r["plume"], r["wind_mps"], r["robots"])].append(r)
    paths = []
    for (plume, wind, robots), rows in sorted(groups.items()):
        name = f"{prefix}_{plume}_U{wind:g}_N{robots}.png"
        title = f"{plume} plume, wind {wind:g} m/s, {robots} robots: detection success vs D1"
        law_d1 = law.d1(min(max(wind, law.wind_min_mps), law.wind_max_mps))
        paths.append(_plot_group(rows, title, out_dir / name, law_d1))
    return paths


def write_report(store: CampaignStore, campaign_id: int, out_dir: str | Path) -> dict:
    """table.json, table.csv, table.md and the PNG plots of one campaign into out_dir."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    camp = store.campaign(campaign_id)
    table = success_table(store.iter_trials_for_stats(campaign_id))
    (out_dir / "table.json").write_text(table_json(table) + "\n")
    with open(out_dir / "table.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TABLE_FIELDS + ("d1_is_law",))
        for r in table:
            w.writerow([r[f] for f in TABLE_FIELDS] + [r["d1_is_law"]])
    counts = store.counts(campaign_id)
    header = (f"# Campaign {camp['name']} (id {campaign_id})\n\n{counts['done']} of {counts['total']} trials done, "
              f"{counts['successes']} successes. Master seed {camp['master_seed']}.\n\n")
    (out_dir / "table.md").write_text(header + table_markdown(table))
    from swarmd.law import resolve_law

    plots = plot_success(table, out_dir, law=resolve_law(store.spec_of(campaign_id).swarm.law))
    return {"table": table, "plots": [str(p) for p in plots], "out": str(out_dir)}
