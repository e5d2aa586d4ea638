"""Result files as the markdown tables a researcher reads (the Jobs tab shows a finished job's
results with them): a ``workbench eval`` results.json, or any CSV / JSON table."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from workbench.runners.evaluation import format_rate


def _md_table(head: list[str], rows: list[list[str]]) -> str:
    cell = lambda x: str(x).replace("|", "/").replace("\n", " ")  # noqa: E731
    md = ["| " + " | ".join(cell(h) for h in head) + " |", "|" + "---|" * len(head)]
    md += ["| " + " | ".join(cell(c) for c in list(r) + [""] * (len(head) - len(r))) + " |" for r in rows]
    return "\n".join(md)


def _pct(mean, std=None) -> str:
    """A success rate in percent, with its std over seeds where given (the tables' format_rate)."""
    if mean is None or (isinstance(mean, float) and mean != mean):
        return "--"
    return f"{mean:.1f} %" if std is None else f"{format_rate(mean, std)} %"


def eval_results_markdown(d: dict, name: str = "results.json", max_episodes: int = 12) -> str:
    """A ``workbench eval`` results dict (schema in :mod:`workbench.runners.evaluation`) as the tables a
    researcher reads: the headline success rate over seeds, success up to each chained target,
    one row per seed, the failure reasons and the first episodes."""
    n = int(d.get("num_targets") or 1)
    seeds = d.get("seeds") or []
    split = "unseen layouts" if d.get("unseen_layouts") else "training layouts"
    title = (
        f"**{d.get('task', '?')} · {d.get('label') or d.get('method', '?')}** · `{name}` · scale {d.get('scale', '?')} · "
        f"{len(seeds)} seed{'s' if len(seeds) != 1 else ''} × {d.get('episodes_per_seed', '?')} episodes · "
        f"{n} target{'s' if n != 1 else ''} · {split} · max {d.get('max_steps', '?')} steps"
    )
    tr_mean, tr_std = d.get("targets_rate_mean") or [], d.get("targets_rate_std") or []
    head = ["success (mean ± std over seeds)"]
    row = [_pct(d.get("success_rate_mean"), d.get("success_rate_std", 0.0))]
    if n > 1:
        head += [f"≥ {k} target{'s' if k > 1 else ''}" for k in range(1, len(tr_mean) + 1)]
        row += [_pct(m, s) for m, s in zip(tr_mean, tr_std + [0.0] * len(tr_mean))]
    mean_steps = d.get("mean_steps")
    head += ["mean steps", "wall"]
    row += [
        "--" if mean_steps is None or mean_steps != mean_steps else f"{mean_steps:.0f}",
        f"{float(d.get('wall_s') or 0.0):.0f} s",
    ]
    parts = [title, _md_table(head, [row])]
    per_seed = d.get("per_seed") or []
    if per_seed:
        shead = ["seed", "episodes", "success"] + ([f"≥ {k}" for k in range(1, n + 1)] if n > 1 else [])
        srows = [
            [str(p.get("seed")), str(p.get("episodes")), _pct(p.get("success_rate"))]
            + ([_pct(x) for x in p.get("targets_rate", [])] if n > 1 else [])
            for p in per_seed
        ]
        parts += ["**per seed**", _md_table(shead, srows)]
    reasons = d.get("failure_reasons") or {}
    if reasons:
        parts += ["**failures**", _md_table(["reason", "episodes"], [[_fmt(k), str(v)] for k, v in reasons.items()])]
    eps = d.get("episodes") or []
    if eps:
        erows = [
            [
                str(e.get("seed")),
                str(e.get("episode_index")),
                str(e.get("layout_seed", "")),
                "✓" if e.get("success") else "✗",
                f"{e.get('targets_done', 0)}/{e.get('num_targets', n)}",
                str(e.get("steps")),
                _fmt(e.get("failure_reason") or ""),
            ]
            for e in eps[:max_episodes]
        ]
        more = f" (first {max_episodes} of {len(eps)})" if len(eps) > max_episodes else ""
        parts += [
            f"**episodes{more}**",
            _md_table(["seed", "ep", "layout", "success", "targets", "steps", "failure"], erows),
        ]
    return "\n\n".join(parts)


def results_markdown(path: Path | str, max_rows: int = 20) -> str:
    """A result file as markdown tables: a ``workbench eval`` results.json (its schema, see
    :func:`eval_results_markdown`), else a CSV, a list of flat dicts or one dict as key/value rows."""
    path = Path(path)
    try:
        if path.suffix == ".csv":
            rows = list(csv.reader(io.StringIO(path.read_text())))
        else:
            obj = json.loads(path.read_text())
            if isinstance(obj, dict) and str(obj.get("schema", "")).startswith("workbench.eval/"):
                return eval_results_markdown(obj, path.name)
            if isinstance(obj, dict) and all(not isinstance(v, (dict, list)) for v in obj.values()):
                rows = [["key", "value"]] + [[str(k), _fmt(v)] for k, v in obj.items()]
            elif isinstance(obj, list) and obj and all(isinstance(r, dict) for r in obj):
                keys = list(dict.fromkeys(k for r in obj for k in r))
                rows = [keys] + [[_fmt(r.get(k, "")) for k in keys] for r in obj]
            elif isinstance(obj, dict):
                rows = [["key", "value"]] + [[str(k), _fmt(v)] for k, v in obj.items()]
            else:
                return f"`{path.name}`: not a table"
    except (OSError, json.JSONDecodeError, csv.Error) as exc:
        return f"`{path.name}`: unreadable ({exc})"
    if not rows:
        return f"`{path.name}`: empty"
    head, body = rows[0], rows[1 : max_rows + 1]
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    md += ["| " + " | ".join(r + [""] * (len(head) - len(r))) + " |" for r in body]
    return f"**{path.name}**\n\n" + "\n".join(md)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    s = json.dumps(v) if isinstance(v, (dict, list)) else str(v)
    return s[:60].replace("|", "/")
