"""Success-rate tables, pooled comparisons and plots like the paper's Figs 19, 23 and 24, with the
coverage model's prediction beside every measured rate.

One table row per configuration and rule (swarmd.rules): the measured rate (successes of the real
source over the trials, 95 % Wilson interval), where the plume allows it the virtual-source rate
(each recorded formation scored against a grid of sources over the source region, sim/trial.py;
mean over the trials with a 95 % t interval), and `model_expected`, the coverage model's rate for the
configuration's ideal formation over the same region (swarmd.supervisor.expect). A trial whose
formation was never established counts as a failure for every rule (virtual score 0).
"""

from __future__ import annotations

import csv
import itertools
import json
from collections import defaultdict
from pathlib import Path

from swarmd.control import formations as formation_table
from swarmd.rules import RULES, check_rule
from swarmd.supervisor.records import CampaignStore
from swarmd.supervisor.stats import difference_interval, fisher_p, mean_interval, welch, wilson_interval

TABLE_FIELDS = ("formation", "d1_m", "robots", "wind_mps", "plume", "rule", "trials", "successes", "rate", "ci_low",
                "ci_high", "virtual_rate", "virtual_ci_low", "virtual_ci_high", "model_expected", "established")
COMPARISON_FIELDS = ("rule", "pooled", "group", "a", "b", "successes_a", "trials_a", "successes_b", "trials_b",
                     "rate_a", "rate_b", "difference", "ci_low", "ci_high", "p_value", "virtual_a", "virtual_b",
                     "virtual_difference", "virtual_ci_low", "virtual_ci_high", "virtual_p_value")


def _verdicts(row) -> dict[str, bool]:
    """Every rule's verdict on one stored trial. A trial recorded before the rules existed has its
    one success, which was the any-robot rule."""
    outcome = {}
    try:
        outcome = json.loads(row["outcome_json"] or "{}") if "outcome_json" in row.keys() else {}
    except (TypeError, ValueError):
        outcome = {}
    rules = outcome.get("rules") if isinstance(outcome, dict) else None
    if isinstance(rules, dict) and all(r in rules for r in RULES):
        return {r: bool(rules[r]) for r in RULES}
    return {"any-robot": bool(row["success"])}


def _virtual(row) -> dict[str, float] | None:
    try:
        outcome = json.loads(row["outcome_json"] or "{}") if "outcome_json" in row.keys() else {}
    except (TypeError, ValueError):
        return None
    v = outcome.get("virtual") if isinstance(outcome, dict) else None
    if isinstance(v, dict) and isinstance(v.get("rates"), dict):
        return {r: float(v["rates"][r]) for r in RULES if r in v["rates"]}
    return None


def _key(r) -> tuple:
    return (r["plume"], float(r["wind_mps"]), int(r["robots"]), r["formation"], round(float(r["d1_m"]), 6))


def _order(formation: str) -> int:
    names = formation_table.names()
    return names.index(formation) if formation in names else len(names)


def success_table(rows, confidence: float = 0.95, spec=None) -> list[dict]:
    """Rows (stored trials: plume, wind_mps, robots, formation, d1_spec, d1_m, success, established,
    outcome_json, config_key) -> one dict per configuration and rule, sorted for reading, with the
    model's prediction when `spec` (the campaign's) is given."""
    groups: dict[tuple, dict] = {}
    for r in rows:
        key = _key(r)
        g = groups.setdefault(key, {"n": 0, "established": 0, "ok": defaultdict(int), "virtual": defaultdict(list),
                                    "law": False, "config_key": r["config_key"] if "config_key" in r.keys() else None,
                                    "rules": set()})
        g["n"] += 1
        est = bool(r["established"]) if "established" in r.keys() and r["established"] is not None else True
        g["established"] += int(est)
        g["law"] = g["law"] or r["d1_spec"] == "law"
        verdicts = _verdicts(r)
        g["rules"].update(verdicts)
        for rule, ok in verdicts.items():
            g["ok"][rule] += int(ok)
        virtual = _virtual(r)
        if virtual is not None or not est:
            for rule in RULES:
                g["virtual"][rule].append(virtual.get(rule, 0.0) if virtual else 0.0)
    model = _model_rates(spec, groups) if spec is not None else {}
    table = []
    for key in sorted(groups, key=lambda k: (k[0], k[1], k[2], _order(k[3]), k[3], k[4])):
        g = groups[key]
        plume, wind, robots, formation, d1 = key
        for rule in [r for r in RULES if r in g["rules"]]:
            n, k = g["n"], g["ok"][rule]
            lo, hi = wilson_interval(k, n, confidence)
            vals = g["virtual"][rule] if len(g["virtual"][rule]) == n else []
            vm, vlo, vhi = mean_interval(vals, confidence) if vals else (None, None, None)
            expected = model.get(key, {}).get(rule) if model.get(key) else None
            table.append({
                "formation": formation, "d1_m": d1, "robots": robots, "wind_mps": wind, "plume": plume, "rule": rule,
                "trials": n, "successes": k, "rate": k / n if n else None, "ci_low": lo, "ci_high": hi,
                "virtual_rate": vm, "virtual_ci_low": vlo, "virtual_ci_high": vhi, "model_expected": expected,
                "established": g["established"], "d1_is_law": g["law"], "virtual_scores": vals,
            })
    return table


def _model_rates(spec, groups) -> dict[tuple, dict]:
    """The model's rates of every configuration in the table (by configuration key)."""
    from swarmd.supervisor.expect import expected
    from swarmd.supervisor.plan import configurations

    by_key = {c.key: c for c in configurations(spec)}
    out = {}
    for key, g in groups.items():
        config = by_key.get(g["config_key"])
        out[key] = expected(spec, config) if config is not None else None
    return out


def table_json(table: list[dict]) -> str:
    return json.dumps([{f: row[f] for f in TABLE_FIELDS} for row in table], indent=2)


def _f(v, fmt="{:.2f}") -> str:
    return "-" if v is None else fmt.format(v)


def table_markdown(table: list[dict]) -> str:
    lines = [
        "| plume | wind (m/s) | robots | formation | D1 (m) | rule | trials | established | successes | rate | 95% CI |"
        " virtual rate | 95% CI | model |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        d1 = f"{r['d1_m']:.2f}" + (" (law)" if r["d1_is_law"] else "")
        vci = "-" if r["virtual_rate"] is None else f"[{r['virtual_ci_low']:.3f}, {r['virtual_ci_high']:.3f}]"
        lines.append(
            f"| {r['plume']} | {r['wind_mps']:g} | {r['robots']} | {r['formation']} | {d1} | {r['rule']} | {r['trials']} |"
            f" {r['established']} | {r['successes']} | {_f(r['rate'])} | [{r['ci_low']:.2f}, {r['ci_high']:.2f}] |"
            f" {_f(r['virtual_rate'], '{:.3f}')} | {vci} | {_f(r['model_expected'], '{:.3f}')} |"
        )
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- pooled comparisons


def comparisons(table: list[dict], confidence: float = 0.95) -> list[dict]:
    """Every pair of formations compared, per rule, on the trials pooled (a) over everything,
    (b) per plume and robot count (over D1 and wind), (c) per D1 (over plume, robots and wind):
    the difference of success rates with Newcombe's 95 % interval and Fisher's exact p-value, and,
    where every trial has one, the difference of mean virtual-source rates with Welch's interval
    and p-value."""
    forms = sorted({r["formation"] for r in table}, key=lambda f: (_order(f), f))
    out = []
    groupings = (("all", lambda r: "all"), ("plume, robots", lambda r: f"{r['plume']}, N={r['robots']}"),
                 ("D1", lambda r: f"D1={r['d1_m']:.2f}" + (" (law)" if r["d1_is_law"] else "")))
    for rule in [x for x in RULES if any(r["rule"] == x for r in table)]:
        rows = [r for r in table if r["rule"] == rule]
        for pooled, key in groupings:
            groups: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
            for r in rows:
                groups[key(r)][r["formation"]].append(r)
            for gname in sorted(groups, key=lambda s: (len(s), s)):
                g = groups[gname]
                for a, b in itertools.combinations([f for f in forms if f in g], 2):
                    out.append(_compare(rule, pooled, gname, a, g[a], b, g[b], confidence))
    return out


def _compare(rule, pooled, group, a, rows_a, b, rows_b, confidence) -> dict:
    ka, na = sum(r["successes"] for r in rows_a), sum(r["trials"] for r in rows_a)
    kb, nb = sum(r["successes"] for r in rows_b), sum(r["trials"] for r in rows_b)
    d, lo, hi = difference_interval(ka, na, kb, nb, confidence)
    row = {"rule": rule, "pooled": pooled, "group": group, "a": a, "b": b, "successes_a": ka, "trials_a": na,
           "successes_b": kb, "trials_b": nb, "rate_a": ka / na if na else None, "rate_b": kb / nb if nb else None,
           "difference": d, "ci_low": lo, "ci_high": hi, "p_value": fisher_p(ka, na, kb, nb),
           "virtual_a": None, "virtual_b": None, "virtual_difference": None, "virtual_ci_low": None,
           "virtual_ci_high": None, "virtual_p_value": None}
    va = [v for r in rows_a for v in r["virtual_scores"]]
    vb = [v for r in rows_b for v in r["virtual_scores"]]
    if all(r["virtual_scores"] for r in rows_a + rows_b) and va and vb:
        vd, vlo, vhi, vp = welch(va, vb, confidence)
        row.update(virtual_a=sum(va) / len(va), virtual_b=sum(vb) / len(vb), virtual_difference=vd,
                   virtual_ci_low=vlo, virtual_ci_high=vhi, virtual_p_value=vp)
    return row


def comparisons_markdown(rows: list[dict]) -> str:
    lines = ["| rule | pooled over | group | a vs b | a | b | difference [95% CI] | p (Fisher) |"
             " virtual a | virtual b | virtual difference [95% CI] | p (Welch) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        over = {"all": "everything", "plume, robots": "D1, wind", "D1": "plume, robots, wind"}[r["pooled"]]
        vd = ("-" if r["virtual_difference"] is None else
              f"{r['virtual_difference']:+.3f} [{r['virtual_ci_low']:+.3f}, {r['virtual_ci_high']:+.3f}]")
        lines.append(
            f"| {r['rule']} | {over} | {r['group']} | {r['a']} vs {r['b']} | {r['successes_a']}/{r['trials_a']} |"
            f" {r['successes_b']}/{r['trials_b']} | {r['difference']:+.2f} [{r['ci_low']:+.2f}, {r['ci_high']:+.2f}] |"
            f" {r['p_value']:.3g} | {_f(r['virtual_a'], '{:.3f}')} | {_f(r['virtual_b'], '{:.3f}')} | {vd} |"
            f" {_f(r['virtual_p_value'], '{:.3g}')} |")
    return "\n".join(lines) + "\n"


def comparisons_json(rows: list[dict]) -> str:
    return json.dumps([{f: r[f] for f in COMPARISON_FIELDS} for r in rows], indent=2)


# ---------------------------------------------------------------------------- plots


def _plot_group(table: list[dict], title: str, out: Path, law_d1: float | None = None) -> Path:
    """Rules as rows, formations as columns: measured rate (bars, Wilson CI), virtual-source rate
    (dots, t CI), the model's prediction (line), the law's D1 (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    forms = sorted({r["formation"] for r in table}, key=lambda f: (_order(f), f))
    rules = [x for x in RULES if any(r["rule"] == x for r in table)]
    fig, axes = plt.subplots(len(rules), len(forms), figsize=(4.4 * len(forms), 3.1 * len(rules)), sharey="row",
                             squeeze=False)
    top = max([r["ci_high"] for r in table] + [r["virtual_ci_high"] or 0 for r in table]
              + [r["model_expected"] or 0 for r in table] + [0.05])
    for i, rule in enumerate(rules):
        for j, formation in enumerate(forms):
            ax = axes[i][j]
            rows = sorted((r for r in table if r["formation"] == formation and r["rule"] == rule), key=lambda r: r["d1_m"])
            if not rows:
                ax.set_visible(False)
                continue
            x = [r["d1_m"] for r in rows]
            y = [r["rate"] for r in rows]
            err = [[r["rate"] - r["ci_low"] for r in rows], [r["ci_high"] - r["rate"] for r in rows]]
            width = 0.55 * min((b - a for a, b in zip(x, x[1:])), default=0.4)
            colours = ["tab:orange" if r["d1_is_law"] else "tab:blue" for r in rows]
            ax.bar(x, y, width=width, color=colours, alpha=0.5, yerr=err, capsize=3, ecolor="0.6",
                   label="measured (real source)")
            for xi, r in zip(x, rows):
                ax.annotate(f"{r['successes']}/{r['trials']}", (xi, r["ci_high"]), textcoords="offset points",
                            xytext=(0, 2), ha="center", fontsize=6)
            vr = [r for r in rows if r["virtual_rate"] is not None]
            if vr:
                ax.errorbar([r["d1_m"] for r in vr], [r["virtual_rate"] for r in vr],
                            yerr=[[r["virtual_rate"] - r["virtual_ci_low"] for r in vr],
                                  [r["virtual_ci_high"] - r["virtual_rate"] for r in vr]],
                            fmt="o", ms=4, color="k", capsize=2, label="virtual sources")
            mr = [r for r in rows if r["model_expected"] is not None]
            if mr:
                ax.plot([r["d1_m"] for r in mr], [r["model_expected"] for r in mr], "-", color="tab:green", lw=1.5,
                        marker="_", label="model (ideal formation)")
            if law_d1 is not None:
                ax.axvline(law_d1, color="tab:red", ls="--", lw=1, label=f"law D1 = {law_d1:.2f} m")
            ax.set_title(f"{formation}: {rule}", fontsize=9)
            ax.set_ylim(0, min(1.05, top * 1.2))
            ax.grid(axis="y", alpha=0.3)
            if i == len(rules) - 1:
                ax.set_xlabel("D1 (m)")
            if j == 0:
                ax.set_ylabel("success rate")
    handles, labels = next((a.get_legend_handles_labels() for a in axes.ravel() if a.get_visible()), ([], []))
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def plot_success(table: list[dict], out_dir: str | Path, prefix: str = "success", law=None) -> list[Path]:
    """One PNG per (plume, wind, robots): success rate vs D1 for every rule and formation, with the
    model's prediction and the law's D1 at that wind (a SpacingLaw, eq 9 by default)."""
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


def campaign_table(store: CampaignStore, campaign_id: int, rule: str | None = None) -> list[dict]:
    """The campaign's table (every rule, or one), with the model's predictions."""
    spec = store.spec_of(campaign_id)
    table = success_table(store.iter_trials_for_stats(campaign_id), spec=spec)
    if rule is not None:
        rule = check_rule(rule, "--rule")
        table = [r for r in table if r["rule"] == rule]
    return table


def write_report(store: CampaignStore, campaign_id: int, out_dir: str | Path, rule: str | None = None) -> dict:
    """table.{json,csv,md}, comparisons.{json,md} and the PNG plots of one campaign into out_dir."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    camp = store.campaign(campaign_id)
    spec = store.spec_of(campaign_id)
    table = campaign_table(store, campaign_id, rule)
    (out_dir / "table.json").write_text(table_json(table) + "\n")
    with open(out_dir / "table.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TABLE_FIELDS + ("d1_is_law",))
        for r in table:
            w.writerow([r[f] for f in TABLE_FIELDS] + [r["d1_is_law"]])
    comp = comparisons(table)
    (out_dir / "comparisons.json").write_text(comparisons_json(comp) + "\n")
    counts = store.counts(campaign_id)
    sr = spec.swarm.source_region
    region = ("" if sr is None else f" Sources drawn over upwind {sr.upwind_m[0]:g} to {sr.upwind_m[1]:g} m, across "
              f"{sr.crosswind_m[0]:g} to {sr.crosswind_m[1]:g} m of the release point.")
    header = (f"# Campaign {camp['name']} (id {campaign_id})\n\n{counts['done']} of {counts['total']} trials done, "
              f"{counts['successes']} successes by its rule ({spec.trial.success}, S_th = {spec.trial.s_th:g})."
              f" Master seed {camp['master_seed']}.{region}\n\n")
    (out_dir / "table.md").write_text(header + table_markdown(table))
    (out_dir / "comparisons.md").write_text(f"# Campaign {camp['name']}: pooled comparisons\n\n"
                                            + comparisons_markdown(comp))
    from swarmd.law import resolve_law

    plots = plot_success(table, out_dir, law=resolve_law(spec.swarm.law))
    return {"table": table, "comparisons": comp, "plots": [str(p) for p in plots], "out": str(out_dir)}
