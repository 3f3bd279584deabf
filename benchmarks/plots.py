"""PNG plots of a result document (matplotlib, Agg backend: no display needed).

* ``<p>-time_per_point.png``: log-log time per point against N, one line per case, the floor
  dashed; panels: one quaternion per point / one shared quaternion / forward + backward, by dtype.
* ``<p>-efficiency.png``: floor / time against N, same panels.
* ``<p>-bars.png``: time per point of every case at the evaluation size, by dtype, log scale.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # before pyplot: files only, no display

import matplotlib.pyplot as plt

from .cases import GROUP_ORDER

#: panels: (title, case groups, floor name)
PANELS = (
    ("one quaternion per point", ("form", "peer"), "floor/7r3w"),
    ("one shared quaternion", ("shared", "shared-peer"), "floor/3r3w"),
    ("forward + backward", ("grad", "grad-peer"), "floor/7r3w+10r7w"),
)
_LIBRARY = {"form", "out", "shared", "grad", "threads", "half", "graph"}
_GROUP_COLOR = {
    "form": "tab:blue",
    "out": "tab:blue",
    "peer": "tab:orange",
    "shared": "tab:green",
    "shared-peer": "tab:olive",
    "grad": "tab:purple",
    "grad-peer": "tab:pink",
    "threads": "tab:cyan",
    "codegen": "tab:red",
    "compose": "tab:gray",
    "half": "tab:blue",
    "graph": "tab:purple",
    "reference": "tab:brown",
}


def _series(doc, case, dtype, key):
    pts = sorted(
        (r["n"], r[key] if key != "time" else r["ns_per_point"])
        for r in doc["results"]
        if r["suite"] == "sweep" and r["case"] == case and r["dtype"] == dtype
    )
    pts = [(n, v) for n, v in pts if v is not None]
    return [p[0] for p in pts], [p[1] for p in pts]


def _cases(doc, groups):
    seen = []
    for r in doc["results"]:
        if r["suite"] == "sweep" and r["group"] in groups and r["case"] not in seen:
            seen.append(r["case"])
    return seen


def _palette():
    # 18 distinct colours (tab10 then Dark2): a panel holds up to 14 lines
    return [plt.get_cmap("tab10")(i) for i in range(10)] + [plt.get_cmap("Dark2")(i) for i in range(8)]


def _style(i: int, group: str):
    library = group in _LIBRARY
    colors = _palette()
    return {
        "color": colors[i % len(colors)],
        "linestyle": "-" if library else "--",
        "marker": "o" if library else "s",
        "markersize": 3.5,
        "linewidth": 1.6 if library else 1.2,
    }


def _grid(doc, key: str, path: Path) -> Path:
    dtypes = doc["config"]["dtypes"]
    panels = [p for p in PANELS if _cases(doc, p[1])]
    fig, axes = plt.subplots(
        len(panels),
        len(dtypes),
        figsize=(7 * len(dtypes) + 2.6, 4.6 * len(panels)),
        squeeze=False,
        constrained_layout=True,
    )
    groups = {c["name"]: c["group"] for c in doc["cases"]}
    floors = {}
    for f in doc["floors"]:
        floors.setdefault((f["name"], f["dtype"]), []).append((f["n"], f["time_s"]["median"] / f["n"] * 1e9))
    for row, (title, panel_groups, floor_name) in enumerate(panels):
        for col, dtype in enumerate(dtypes):
            ax = axes[row][col]
            lowest = 1.0
            for i, case in enumerate(_cases(doc, panel_groups)):
                xs, ys = _series(doc, case, dtype, "time" if key == "time" else "efficiency")
                if xs:
                    ax.plot(xs, ys, label=case, **_style(i, groups.get(case, "")))
                    lowest = min([lowest, *ys])
            if key == "time":
                fl = sorted(floors.get((floor_name, dtype), []))
                if fl:
                    ax.plot(
                        *zip(*fl), color="black", linestyle=":", linewidth=2.0, label="floor (copy of the same bytes)"
                    )
                ax.set_yscale("log")
                ax.set_ylabel("time per point (ns)")
            else:
                # log scale: efficiencies span decades, and a ratio reads the same anywhere on it
                ax.axhline(1.0, color="black", linestyle=":", linewidth=1.5, label="floor (= 1)")
                if row == 0:
                    ax.axhline(0.6, color="gray", linestyle="-.", linewidth=1.0, label="target at N=4e6 (0.6)")
                ax.set_yscale("log")
                ax.set_ylim(max(lowest / 1.5, 1e-4), 1.6)
                ax.set_ylabel("efficiency (floor / time, log scale)")
            ax.set_xscale("log")
            ax.set_xlabel("N (points)")
            ax.set_title(f"{title}, {dtype}")
            ax.grid(True, which="both", alpha=0.3)
            # one legend per row, outside the last panel, so no line hides behind it
            if col == len(dtypes) - 1 and ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    device = "GPU" if doc["device"] == "cuda" else "CPU"
    what = "Time per point" if key == "time" else "Efficiency"
    fig.suptitle(
        f"quatbatch {device} benchmark: {what.lower()} against N ({doc['machine']['cpu_model'] if device == 'CPU' else doc['machine']['cuda']['name']})"
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _bars(doc, path: Path) -> Path | None:
    n = doc["targets"]["n"]
    dtypes = doc["config"]["dtypes"]
    groups_order = list(GROUP_ORDER)
    fig, axes = plt.subplots(1, len(dtypes), figsize=(8 * len(dtypes), 9), squeeze=False, constrained_layout=True)
    any_bar = False
    for col, dtype in enumerate(dtypes):
        rows = [r for r in doc["results"] if r["suite"] == "sweep" and r["n"] == n and r["dtype"] == dtype]
        rows.sort(key=lambda r: (groups_order.index(r["group"]), r["ns_per_point"]))
        ax = axes[0][col]
        if not rows:
            ax.set_visible(False)
            continue
        any_bar = True
        y = list(range(len(rows)))[::-1]
        ax.barh(y, [r["ns_per_point"] for r in rows], color=[_GROUP_COLOR[r["group"]] for r in rows])
        ax.set_yticks(y, [r["case"] for r in rows], fontsize=8)
        for yi, r in zip(y, rows):
            eff = r["efficiency"]
            ax.text(
                r["ns_per_point"] * 1.05,
                yi,
                f"{r['ns_per_point']:.3g} ns" + (f"  (eff {eff:.2f})" if eff is not None else ""),
                va="center",
                fontsize=7,
            )
        floor = next(
            (f for f in doc["floors"] if f["name"] == "floor/7r3w" and f["n"] == n and f["dtype"] == dtype), None
        )
        if floor:
            ax.axvline(floor["time_s"]["median"] / n * 1e9, color="black", linestyle=":", label="forward floor (copy)")
            ax.legend(fontsize=8, loc="lower right")
        ax.set_xscale("log")
        xmax = max(r["ns_per_point"] for r in rows)
        ax.set_xlim(right=xmax * 6)
        ax.set_xlabel("time per point (ns, log scale)")
        ax.set_title(f"N = {n:,}, {dtype}")
        ax.grid(True, axis="x", which="both", alpha=0.3)
    if not any_bar:
        plt.close(fig)
        return None
    fig.suptitle("All cases at one size (colour: group; efficiency = floor / time against each case's own bytes)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_all(doc: dict, out: Path, prefix: str) -> list[Path]:
    """Write the three plots; return their paths."""
    out = Path(out)
    paths = [
        _grid(doc, "time", out / f"{prefix}-time_per_point.png"),
        _grid(doc, "efficiency", out / f"{prefix}-efficiency.png"),
    ]
    bars = _bars(doc, out / f"{prefix}-bars.png")
    if bars:
        paths.append(bars)
    return paths
