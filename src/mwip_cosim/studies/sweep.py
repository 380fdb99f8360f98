"""``mwip-cosim sweep``: Monte Carlo co-simulations over an uncertainty box, on dask.

Each point of a scrambled Sobol sequence (:class:`scipy.stats.qmc.Sobol`, seeded) over
:data:`DEFAULT_BOX` is one co-simulation of the FMU files in a dask worker. The result is a Parquet
table, one row per sample and controller, written atomically after every few results: re-running with
the same seed and ``--out`` skips the samples already there, so a sweep can be resumed. A fall or an FMU
error is a result (``success = False``), not a crash.
"""

from __future__ import annotations

import json
import math
import os
import socket
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mwip.core import NOMINAL, PAPER_DISTURBANCE, TRUE
from mwip_cosim.master import CosimError
from mwip_cosim.scenario.box import DEFAULT_BOX, draw_samples

if TYPE_CHECKING:
    import pandas as pd


#: The result columns after the sampled parameters.
RESULT_COLUMNS = (
    "sample",
    "controller",
    "success",
    "t_fall",
    "late_max_abs_theta_b",
    "sup_abs_tau_tilde_d1",
    "sup_abs_tau_tilde_d2",
    "assumption1_held",
    "max_abs_u",
    "tv_u",
    "wall_time",
    "worker",
    "error",
)


def run_sample(
    fmus_dir: str,
    controller: str,
    sample: Mapping[str, float],
    box: Mapping[str, tuple[str, float, float, str]],
    stop_time: float,
    step: float,
) -> dict:
    """One co-simulation (runs in a dask worker): the sample's metrics, or its failure.

    Parameters
    ----------
    fmus_dir : str
        Directory of the built FMUs (visible to the worker).
    controller : str
        A key of :data:`~.scenario.CONTROLLERS`.
    sample : mapping
        A value of :func:`draw_samples`.
    box : mapping
        The box (FMU variable of each sampled name).
    stop_time : float
        End time [s].
    step : float
        Communication step [s].

    Returns
    -------
    dict
        The sample's parameters and :data:`RESULT_COLUMNS`.
    """
    from mwip.core import TSMC_NDO_GAINS
    from mwip_cosim.scenario import simulate_closed_loop
    from mwip_cosim.scenario.metrics import late_max_abs

    row = {**sample, "controller": controller, "error": "", "worker": _worker_name()}
    t0 = time.perf_counter()
    try:
        parameters = {box[name][0]: value for name, value in sample.items() if name in box}
        result = simulate_closed_loop(fmus_dir, controller, stop_time=stop_time, step=step, parameters=parameters)
        t = result["time"]
        fallen = result["plant.fallen"].astype(bool)
        u = result["controller.u"]
        row["t_fall"] = float(t[np.argmax(fallen)]) if fallen.any() else math.nan
        row["late_max_abs_theta_b"] = late_max_abs(t, result["plant.theta_b"]) if not fallen.any() else math.nan
        row["max_abs_u"] = float(np.max(np.abs(u)))
        row["tv_u"] = float(np.sum(np.abs(np.diff(u))))
        plant = replace(TRUE, **{k: sample[k] for k in ("mb", "Ib", "l") if k in sample})
        amplitude, omega, phase = PAPER_DISTURBANCE
        disturbance = (sample.get("tau_ex_amplitude", amplitude), sample.get("tau_ex_omega", omega), phase)
        upright = ~fallen
        columns = {name: result[name][upright] for name in result.names}
        from mwip_cosim.scenario.metrics import sampled_disturbance

        _, tilde = sampled_disturbance(t[upright], columns, plant, NOMINAL, disturbance)
        sup = np.abs(tilde).max(axis=0)
        row["sup_abs_tau_tilde_d1"], row["sup_abs_tau_tilde_d2"] = float(sup[0]), float(sup[1])
        row["assumption1_held"] = bool(sup[0] <= TSMC_NDO_GAINS.d1 and sup[1] <= TSMC_NDO_GAINS.d2)
        row["success"] = bool(result.completed and not fallen.any())
        if not result.completed:
            row["error"] = result.message
    except Exception as exc:  # a failed sample is a result
        row.update(success=False, error=f"{type(exc).__name__}: {exc}")
    row["wall_time"] = time.perf_counter() - t0
    for name in RESULT_COLUMNS:
        row.setdefault(name, math.nan)
    return row


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except Exception:  # not in a dask worker
        return f"{socket.gethostname()}:{os.getpid()}"


def _write_table(rows: Sequence[dict], path: Path) -> None:
    import pandas as pd

    from mwip_cosim.reporting.files import atomic_write

    frame = pd.DataFrame(list(rows)).sort_values(["sample", "controller"]).reset_index(drop=True)
    atomic_write(path, lambda f: frame.to_parquet(f, index=False), binary=True)


def sweep(
    fmus_dir: str | Path,
    out: str | Path,
    samples: int,
    seed: int = 0,
    controllers: Sequence[str] = ("tsmc-ndo",),
    stop_time: float = 30.0,
    step: float = 1e-3,
    workers: int = 2,
    scheduler: str | None = None,
    box: Mapping[str, tuple[str, float, float, str]] = DEFAULT_BOX,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Run (or resume) a sweep and write ``OUT/results.parquet`` and ``OUT/report.md``.

    Parameters
    ----------
    fmus_dir : str or pathlib.Path
        Directory of the built FMUs.
    out : str or pathlib.Path
        Output directory.
    samples : int
        Number of samples.
    seed : int, optional
        Seed of the sequence; a resumed sweep must use the same one (it may ask for more samples).
    controllers : sequence of str, optional
        Controllers to run on every sample.
    stop_time : float, optional
        End time [s].
    step : float, optional
        Communication step [s].
    workers : int, optional
        Workers of the ``distributed.LocalCluster`` (ignored with ``scheduler``).
    scheduler : str, optional
        Address of an existing dask scheduler.
    box : mapping, optional
        The uncertainty box.
    progress : callable, optional
        Receives ``(done, total)``.

    Returns
    -------
    pathlib.Path
        The Parquet table.
    """
    import pandas as pd
    from distributed import Client, LocalCluster, as_completed

    fmus_dir, out = Path(fmus_dir).resolve(), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = out / "results.parquet"
    settings = {
        "samples": samples,
        "seed": seed,
        "stop_time": stop_time,
        "step": step,
        "box": {k: list(v) for k, v in box.items()},
    }
    settings_file = out / "sweep.json"
    rows: list[dict] = []
    if table.exists() and settings_file.exists():
        previous = json.loads(settings_file.read_text())
        same = {k: previous.get(k) for k in ("seed", "stop_time", "step", "box")} == {
            k: settings[k] for k in ("seed", "stop_time", "step", "box")
        }
        if not same:
            raise CosimError(f"{out} holds a sweep with other settings ({settings_file}); use another --out")
        rows = pd.read_parquet(table).to_dict("records")
    settings_file.write_text(json.dumps(settings, indent=2) + "\n")
    done = {(int(r["sample"]), r["controller"]) for r in rows}
    todo = [(s, c) for s in draw_samples(samples, seed, box) for c in controllers if (s["sample"], c) not in done]
    total = samples * len(controllers)
    if progress:
        progress(total - len(todo), total)
    if todo:
        cluster = (
            None
            if scheduler
            else LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        )
        client = Client(scheduler or cluster)
        try:
            futures = [
                client.submit(run_sample, str(fmus_dir), c, s, box, stop_time, step, pure=False) for s, c in todo
            ]
            last_write = time.monotonic()
            for future in as_completed(futures):
                rows.append(future.result())
                if progress:
                    progress(total - len(todo) + len(rows) - len(done), total)
                if time.monotonic() - last_write > 5.0:  # checkpoint: a killed sweep resumes from here
                    _write_table(rows, table)
                    last_write = time.monotonic()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    _write_table(rows, table)
    write_report(pd.read_parquet(table), out, box)
    return table


def write_report(
    frame: pd.DataFrame, out: Path, box: Mapping[str, tuple[str, float, float, str]] = DEFAULT_BOX
) -> Path:
    """``OUT/report.md`` with the success region, the precision histograms, the controllers compared.

    Parameters
    ----------
    frame : pandas.DataFrame
        The results table.
    out : pathlib.Path
        Output directory (the figures go beside the report).
    box : mapping, optional
        The uncertainty box.

    Returns
    -------
    pathlib.Path
        The report.
    """
    from mwip_cosim.reporting.files import atomic_write
    from mwip_cosim.reporting.plots import _pyplot

    plt = _pyplot()
    names = [n for n in box if n in frame.columns]
    pairs = [("mb", "theta_b0"), ("tau_ex_amplitude", "tau_ex_omega"), ("l", "Ib"), ("mb", "tau_ex_amplitude")]
    pairs = [(a, b) for a, b in pairs if a in names and b in names]
    controllers = list(dict.fromkeys(frame["controller"]))
    fig, axes = plt.subplots(
        len(controllers),
        len(pairs),
        figsize=(4 * len(pairs), 3.4 * len(controllers)),
        squeeze=False,
        constrained_layout=True,
    )
    for i, c in enumerate(controllers):
        sub = frame[frame["controller"] == c]
        for j, (a, b) in enumerate(pairs):
            ax = axes[i][j]
            ok = sub["success"].astype(bool)
            ax.scatter(sub[a][ok], sub[b][ok], s=14, c="C2", label="balanced")
            ax.scatter(sub[a][~ok], sub[b][~ok], s=18, c="C3", marker="x", label="fell or failed")
            ax.set(xlabel=f"{a} [{box[a][3]}]", ylabel=f"{b} [{box[b][3]}]", title=c)
            ax.legend(fontsize=7)
    fig.savefig(out / "success_region.png", dpi=100)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    for c in controllers:
        late = frame[(frame["controller"] == c) & frame["success"].astype(bool)]["late_max_abs_theta_b"].dropna()
        if len(late):
            ax.hist(np.log10(late), bins=20, alpha=0.6, label=c)
    ax.set(xlabel="log10 late max|theta_b| over t >= 5 s [rad]", ylabel="samples", title="Precision")
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    else:
        ax.text(0.5, 0.5, "no balanced run reached t = 5 s", ha="center", transform=ax.transAxes)
    fig.savefig(out / "precision_histogram.png", dpi=100)
    plt.close(fig)
    lines = [
        f"# Robustness sweep: {frame['sample'].nunique()} samples × {len(controllers)} controller(s)",
        "",
        "| parameter | low | high | unit |",
        "|---|---|---|---|",
        *[f"| {n} | {box[n][1]:.4g} | {box[n][2]:.4g} | {box[n][3]} |" for n in names],
        "",
        "| controller | samples | balanced | median late max\\|θb\\| [rad] | worst late max\\|θb\\| [rad] "
        "| Assumption 1 held | median max\\|u\\| [N·m] |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in controllers:
        sub = frame[frame["controller"] == c]
        ok = sub["success"].astype(bool)
        late = sub[ok]["late_max_abs_theta_b"].dropna()
        held = sub["assumption1_held"].astype(float).fillna(0.0)
        lines.append(
            f"| {c} | {len(sub)} | {ok.mean():.0%} | {late.median() if len(late) else math.nan:.3g} | "
            f"{late.max() if len(late) else math.nan:.3g} | {held.mean():.0%} | {sub['max_abs_u'].median():.4g} |"
        )
    failed = frame[~frame["success"].astype(bool)]
    lines += ["", f"Failed samples: {len(failed)} (a fall is a result; an FMU error shows in `error`)."]
    lines += ["", "![success region](success_region.png)", "", "![precision](precision_histogram.png)", ""]
    path = out / "report.md"
    atomic_write(path, lambda f: f.write("\n".join(lines)))
    return path
