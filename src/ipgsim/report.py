"""Bench reports: a Markdown page with Table I, an outcome bar chart and the per-case extra
time distribution, built from the JSON that ``ipgsim bench --json`` writes.

:func:`write_report` writes into a folder:

* ``report.md``: the settings, Table I under the bench's time limit (beside the paper's figures
  for the published cases), the same table for every recorded time limit, both figures, and
  one row per case with each method's outcome and completion time;
* ``outcomes.png``: success / deadlock / collision counts per method, stacked bars;
* ``extra_time.png``: per method, each successful case's completion time minus the centralized
  game's on the same case (s), as points over a box plot; the mean is AET.

Everything is derived from the bench payload (``methods``, ``by_time_limit``, ``runs``), so a
report can be rebuilt later from a saved JSON (``ipgsim report results.json --out DIR``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from ipgsim.storage import run_folder

OUTCOMES = ("success", "deadlock", "collision")
# Okabe-Ito: bluish green, orange, vermillion (colour-blind safe, as in ipgsim.viz)
OUTCOME_COLOURS = {"success": "#009E73", "deadlock": "#E69F00", "collision": "#D55E00"}


class ReportError(ValueError):
    """The payload is not a bench result."""


# how a bench's games were solved (its JSON's resolved ``row_solves``; vectorised before the
# field was recorded)
_ROWS_MD = {"map": "one after another (row_solves map)", "vmap": "vectorised (row_solves vmap)"}


def check_payload(payload: Mapping[str, Any]) -> None:
    """Raise :class:`ReportError` naming the first field the report cannot use: the keys, the
    time limit, each method's table row and each run's case, method and times."""
    missing = [k for k in ("methods", "runs", "time_limit") if k not in payload]
    if missing:
        raise ReportError(f"not an ipgsim bench result (missing {', '.join(missing)})")

    def number(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)

    def bad(where: str, what: str) -> ReportError:
        return ReportError(f"not an ipgsim bench result ({where} {what})")

    t = payload["time_limit"]
    if not (number(t) and t > 0):
        raise bad("time_limit", f"must be a number of seconds > 0, not {t!r}")
    methods = payload["methods"]
    if not isinstance(methods, Mapping) or not methods:
        raise bad("methods", "must map each method to its table row")
    for m, row in methods.items():
        if not isinstance(row, Mapping):
            raise bad(f"methods.{m}", "must be a table row")
        for key in ("success", "deadlock", "collision"):
            v = row.get(key)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
                raise bad(f"methods.{m}.{key}", f"must be a count, not {v!r}")
    runs = payload["runs"]
    if not isinstance(runs, list):
        raise bad("runs", "must be a list")
    for k, r in enumerate(runs):
        if not isinstance(r, Mapping):
            raise bad(f"runs[{k}]", "must be a run")
        for key in ("case", "method"):
            if not isinstance(r.get(key), str):
                raise bad(f"runs[{k}].{key}", f"must be a name, not {r.get(key)!r}")
        for key in ("completion_time", "collision_time"):
            v = r.get(key)
            if v is not None and not number(v):
                raise bad(f"runs[{k}].{key}", f"must be seconds or null, not {v!r}")


def _limit_key(t: float) -> str:
    return f"{t:g}"


def _status(run: Mapping[str, Any], time_limit: float) -> str:
    """A run's outcome under ``time_limit`` (s), re-derived from its recorded times (the rule
    of :meth:`ipgsim.analysis.experiments.CaseResult.status`)."""
    ct, col = run.get("completion_time"), run.get("collision_time")
    if col is not None and col <= time_limit + 1e-9 and (ct is None or col <= ct):
        return "collision"
    if ct is not None and ct <= time_limit + 1e-9:
        return "success"
    # a solver failure ends the run, so it happened at recorded_s (results from before the
    # per-limit statuses were recorded have neither field: their failures read as deadlocks)
    statuses = run.get("status")
    recorded = run.get("recorded_s")
    if (
        isinstance(statuses, Mapping)
        and "solver_failure" in statuses.values()
        and isinstance(recorded, int | float)
        and recorded <= time_limit + 1e-9
    ):
        return "solver_failure"
    return "deadlock"


def extra_times(payload: Mapping[str, Any], time_limit: float | None = None) -> dict[str, list]:
    """Per method (centralized excluded): ``[(case, extra time in s), ...]`` over the cases
    where both the method and the centralized game succeed within ``time_limit``."""
    check_payload(payload)
    t = payload["time_limit"] if time_limit is None else time_limit
    runs = payload["runs"]
    central = {r["case"]: r for r in runs if r["method"] == "centralized"}
    out: dict[str, list] = {}
    for m in payload["methods"]:
        if m == "centralized":
            continue
        vals = []
        for r in runs:
            if r["method"] != m or _status(r, t) != "success":
                continue
            c = central.get(r["case"])
            if c is not None and _status(c, t) == "success":
                vals.append((r["case"], r["completion_time"] - c["completion_time"]))
        out[m] = vals
    return out


def outcome_figure(table: Mapping[str, Mapping[str, Any]], title: str, path: Path) -> Path:
    """Stacked bars of success / deadlock / collision counts per method."""
    methods = list(table)
    fig, ax = plt.subplots(figsize=(1.4 * len(methods) + 2.5, 3.4), layout="constrained")
    bottom = np.zeros(len(methods))
    for k in OUTCOMES:
        vals = np.array([table[m][k] for m in methods], float)
        bars = ax.bar(methods, vals, bottom=bottom, color=OUTCOME_COLOURS[k], label=k)
        for b, v, y0 in zip(bars, vals, bottom, strict=True):
            if v > 0:
                ax.text(
                    b.get_x() + b.get_width() / 2,
                    y0 + v / 2,
                    f"{int(v)}",
                    ha="center",
                    va="center",
                    fontsize=9,
                    color="black",
                )
        bottom += vals
    ax.set_ylabel("cases")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title(title)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax.spines[["top", "right"]].set_visible(False)
    _save(fig, path)
    return path


def empty_reasons(payload: Mapping[str, Any], time_limit: float | None = None) -> dict[str, str]:
    """Per method of :func:`extra_times`, why it has no extra time to show where it has none:
    no centralized runs to compare with, no success of its own, or no case where both it and
    the centralized game succeed."""
    t = payload["time_limit"] if time_limit is None else time_limit
    runs = payload["runs"]
    central = [r for r in runs if r["method"] == "centralized"]
    out = {}
    for m in payload["methods"]:
        if m == "centralized":
            continue
        if not central:
            out[m] = "no centralized runs"
        elif not any(r["method"] == m and _status(r, t) == "success" for r in runs):
            out[m] = "no success"
        else:
            out[m] = "no case where both succeed"
    return out


def extra_time_figure(
    extra: Mapping[str, list],
    title: str,
    path: Path,
    empty: Mapping[str, str] | None = None,
) -> Path:
    """Per method: every case's extra time over centralized (points) over a box plot, the
    mean (AET) marked. ``empty``: per method, the note drawn where it has no extra time
    (default ``no success``); see :func:`empty_reasons`."""
    methods = list(extra)
    fig, ax = plt.subplots(figsize=(1.4 * max(len(methods), 1) + 2.5, 3.4), layout="constrained")
    rng = np.random.default_rng(0)  # horizontal jitter of the points only
    labelled = False  # the legend's entries come from the first method with points
    for i, m in enumerate(methods):
        v = np.array([e for _, e in extra[m]], float)
        if v.size == 0:
            note = (empty or {}).get(m, "no success")
            ax.text(i, 0.0, note, ha="center", va="bottom", fontsize=8)
            continue
        first, labelled = not labelled, True
        ax.boxplot(v, positions=[i], widths=0.5, showfliers=False, medianprops={"color": "k"})
        ax.scatter(
            i + rng.uniform(-0.12, 0.12, v.size),
            v,
            s=14,
            color="#0072B2",
            alpha=0.8,
            zorder=3,
            label="case" if first else None,
        )
        ax.scatter(
            [i],
            [v.mean()],
            marker="D",
            s=36,
            color="#D55E00",
            zorder=4,
            label="mean (AET)" if first else None,
        )
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xticks(range(len(methods)), methods)
    ax.set_xlim(-0.6, len(methods) - 0.4)
    ax.set_ylabel("completion time - centralized (s)")
    ax.set_title(title)
    if any(extra[m] for m in methods):
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax.spines[["top", "right"]].set_visible(False)
    _save(fig, path)
    return path


def _save(fig, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)


def _fmt_aet(v: float | None) -> str:
    return "–" if v is None else f"{v:+.3f}"


def _table_md(
    table: Mapping[str, Mapping[str, Any]], paper: Mapping[str, Mapping[str, Any]] | None
) -> list[str]:
    head = "| method | success | deadlock | collision | AET (s) | success rate (95% CI) |"
    sep = "|---|---:|---:|---:|---:|---|"
    if paper:
        head += " paper: S / D / C, AET |"
        sep += "---|"
    lines = [head, sep]
    for m, row in table.items():
        lo, hi = row.get("success_ci95", [math.nan, math.nan])
        cells = [
            m,
            str(row["success"]),
            str(row["deadlock"]),
            str(row["collision"]),
            # AET is measured against centralized: its own +0.000 is no extra time
            "(baseline)" if m == "centralized" else _fmt_aet(row.get("aet_s")),
            f"{row.get('success_rate', math.nan):.2f} [{lo:.2f}, {hi:.2f}]",
        ]
        if paper:
            p = paper.get(m)
            cells.append(
                f"{p['success']} / {p['deadlock']} / {p['collision']}, {_fmt_aet(p['aet_s'])}"
                if p
                else ("(baseline)" if m == "centralized" else "")
            )
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _cases_md(payload: Mapping[str, Any], time_limit: float) -> list[str]:
    methods = list(payload["methods"])
    by_case: dict[str, dict[str, Any]] = {}
    for r in payload["runs"]:
        by_case.setdefault(r["case"], {})[r["method"]] = r
    lines = ["| case | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for case, rs in by_case.items():
        cells = []
        for m in methods:
            r = rs.get(m)
            if r is None:
                cells.append("")
                continue
            s = _status(r, time_limit)
            if s == "success":
                cells.append(f"success {r['completion_time']:.1f} s")
            elif s == "collision":
                cells.append(f"**collision** {r['collision_time']:.1f} s")
            elif s == "solver_failure":
                cells.append(f"**solver failure** {r['recorded_s']:.1f} s")
            else:
                cells.append("deadlock")
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    return lines


def _machine_md(env: Any) -> list[str]:
    """The line naming the machine and software a bench ran on (none for older results)."""
    if not isinstance(env, Mapping) or not env:
        return []
    cpu = str(env.get("cpu") or "unknown CPU")
    if env.get("cpu_features"):
        cpu += f" ({env['cpu_features']})"
    soft = ", ".join(f"{k} {env[k]}" for k in ("ipgsim", "jax", "jaxlib", "numpy") if k in env)
    return ["", f"Run on {cpu}; {soft}. Knife-edge cases can change outcome on another CPU."]


def _scenario_row_md(table: Mapping[str, Any], planners: Any) -> list[str]:
    """The line saying what a ``scenario`` row is (``--methods scenario``)."""
    if "scenario" not in table:
        return []
    mixes = f" ({'; '.join(map(str, planners))})" if isinstance(planners, list) and planners else ""
    return ["", f"`scenario`: every agent driven by the planner its scenario names{mixes}."]


def _policy_md(policy: Any) -> list[str]:
    """The line saying what a policy row is (``bench --policy``, ``evaluate_policy``)."""
    if not isinstance(policy, Mapping) or "label" not in policy:
        return []
    ref = f" (`{policy['ref']}`)" if policy.get("ref") else ""
    others = policy.get("others")
    beside = (
        f"the others planning with `{others}`"
        if others not in (None, "scenario")
        else "the others as each case names"
    )
    return [
        "",
        f"`{policy['label']}`: your policy{ref} driving agent {policy.get('agent', 0)}, {beside}.",
    ]


def write_report(
    payload: Mapping[str, Any],
    out: str | Path,
    paper: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Path]:
    """Write ``report.md``, ``outcomes.png`` and ``extra_time.png`` for a bench ``payload``
    into the folder ``out`` (created). ``paper``: the published figures per method
    (``success, deadlock, collision, aet_s``), shown beside the table. Returns the paths."""
    check_payload(payload)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t = float(payload["time_limit"])
    table = payload["methods"]
    n_cases = len({r["case"] for r in payload["runs"]})
    what = str(payload.get("scenario", "?"))
    if payload.get("cases") != "custom":  # evaluate_policy's own cases name themselves
        what += f", {payload.get('cases', '?')} cases"
    if payload.get("cases") == "random":
        opts = payload.get("options") or {}
        shown = "".join(f", {k} {v:g}" for k, v in opts.items() if isinstance(v, int | float))
        what += f" (seed {payload.get('seed')}{shown})"
    files = {
        "outcomes": outcome_figure(table, f"{what}: outcomes at {t:g} s", out / "outcomes.png"),
        "extra_time": extra_time_figure(
            extra_times(payload),
            f"extra time over centralized ({t:g} s limit)",
            out / "extra_time.png",
            empty_reasons(payload),
        ),
    }
    lines = [
        f"# ipgsim bench: {what}",
        "",
        f"{n_cases} cases × {len(table)} methods; time limit {t:g} s "
        f"(runs recorded for {payload.get('max_time', t):g} s); bench wall time "
        f"{payload.get('wall_s', math.nan):.0f} s; terminal condition "
        f"{payload.get('terminal', 'constraint')}; a step's games solved "
        f"{_ROWS_MD.get(payload.get('row_solves', 'vmap'), payload.get('row_solves'))}.",
        *_machine_md(payload.get("environment")),
        *_policy_md(payload.get("policy")),
        *_scenario_row_md(table, payload.get("scenario_planners")),
        "",
        "Success: the sum of the agents' distances to their goals drops below 1.0 m. "
        "Collision: two bodies, or a body and an obstacle or the boundary, overlap by more than "
        "0.15 m. Deadlock: neither within the time limit. AET: the mean, over a method's "
        "successful cases, of its completion time minus the centralized game's on the same case.",
        "",
        f"## Table I ({t:g} s)",
        "",
        *_table_md(table, paper),
        "",
        "![outcomes](outcomes.png)",
        "",
        "![extra time over centralized](extra_time.png)",
        "",
    ]
    limits = payload.get("by_time_limit") or {}
    if len(limits) > 1:
        lines += ["## By time limit", ""]
        for key in sorted(limits, key=float):
            lines += [f"### {key} s", "", *_table_md(limits[key], None), ""]
    lines += [f"## Cases ({t:g} s)", "", *_cases_md(payload, t), ""]
    files["report"] = out / "report.md"
    run_folder.write_text(files["report"], "\n".join(lines))
    return files
