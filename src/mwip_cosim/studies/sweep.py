"""``mwip-cosim sweep``: Monte Carlo co-simulations over an uncertainty box, on dask.

Each point of a scrambled Sobol sequence (:class:`scipy.stats.qmc.Sobol`, seeded) over
:data:`DEFAULT_BOX` is one co-simulation of the FMU files in a dask worker. The client ships the FMU files
to every worker through a worker plugin (:func:`ship`: :class:`~.shipping.ShipFmus`, by content hash,
written once per machine, also on workers that join later): no task reads the client's disk, so workers on
other machines run the same sweep. A worker must run the client's mwip-cosim; the plugin checks it.
The result is a Parquet table, one row per sample and controller, written atomically after every few
results: re-running with the same seed and ``--out`` skips the samples already there, so a sweep can be
resumed. A fall or an FMU
error is a result (``success = False``), not a crash.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mwip.core import NOMINAL, PAPER_DISTURBANCE, TRUE
from mwip_cosim.extras import SWEEP, require_extra
from mwip_cosim.files import atomic_write, atomic_write_json
from mwip_cosim.master import CosimError
from mwip_cosim.scenario import PAPER_STEP, PAPER_STOP_TIME
from mwip_cosim.scenario.box import DEFAULT_BOX, draw_samples
from mwip_cosim.studies.shipping import FmuBundle, ShipFmus, ShippedFmus

if TYPE_CHECKING:
    import pandas as pd
    from distributed import Client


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
    fmus: str | FmuBundle | ShippedFmus,
    controller: str,
    sample: Mapping[str, float],
    box: Mapping[str, tuple[str, float, float, str]],
    stop_time: float,
    step: float,
) -> dict:
    """One co-simulation (runs in a dask worker): the sample's metrics, or its failure.

    Parameters
    ----------
    fmus : str, FmuBundle or ShippedFmus
        The FMU files: shipped to the worker's machine (:class:`~.shipping.ShipFmus`), carried along, or a
        directory the worker can see. Not finding them is an error of the sweep, not a result.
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

    fmus_dir = fmus if isinstance(fmus, str | Path) else fmus.directory()  # raises: the sweep stops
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


def _version() -> str:
    from importlib.metadata import version

    return version("mwip-cosim")


def ship(client: Client, bundle: FmuBundle, timeout: float = 60.0) -> ShippedFmus:
    """Put the bundle's files on every worker's machine, now and on workers that join later.

    Parameters
    ----------
    client : distributed.Client
        The sweep's client.
    bundle : FmuBundle
        The FMU files.
    timeout : float, optional
        How long to wait for a first worker [s].

    Returns
    -------
    ShippedFmus
        What the tasks take.

    Raises
    ------
    CosimError
        If no worker joins, or a worker cannot take them: it runs another mwip-cosim, has none, or cannot write
        its cache (the worker's message).
    """
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (TimeoutError, OSError):
        raise CosimError(f"no dask worker joined the scheduler within {timeout:g} s") from None
    plugin = ShipFmus(bundle, _version())
    try:
        responses = client.register_plugin(plugin, name=plugin.name)
    except Exception as exc:  # a worker that cannot unpickle the plugin (no mwip-cosim there) or refuses it
        raise CosimError(f"a dask worker cannot take the FMUs: {type(exc).__name__}: {exc}") from None
    refused = {w: r for w, r in (responses or {}).items() if isinstance(r, dict) and r.get("status") != "OK"}
    if refused:
        worker, response = sorted(refused.items())[0]
        raise CosimError(f"dask worker {worker} cannot take the FMUs: {response.get('exception', response)}")
    return ShippedFmus(bundle.digest)


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except Exception:  # not in a dask worker
        return f"{socket.gethostname()}:{os.getpid()}"


def _write_table(rows: Sequence[dict], path: Path) -> None:
    import pandas as pd

    frame = pd.DataFrame(list(rows)).sort_values(["sample", "controller"]).reset_index(drop=True)
    atomic_write(path, lambda f: frame.to_parquet(f, index=False), binary=True)


def sweep(
    fmus_dir: str | Path,
    out: str | Path,
    samples: int,
    seed: int = 0,
    controllers: Sequence[str] = ("tsmc-ndo",),
    stop_time: float = PAPER_STOP_TIME,
    step: float = PAPER_STEP,
    workers: int = 2,
    scheduler: str | None = None,
    box: Mapping[str, tuple[str, float, float, str]] = DEFAULT_BOX,
    progress: Callable[[int, int], None] | None = None,
    connect_timeout: float = 30.0,
) -> Path:
    """Run (or resume) a sweep and write ``OUT/results.parquet`` (its report: :mod:`mwip_cosim.reporting.sweep`).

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
    connect_timeout : float, optional
        How long to try reaching ``scheduler`` [s]. Its security (TLS certificates) is dask's configuration
        (``distributed.comm.tls``), as for any dask client.

    Returns
    -------
    pathlib.Path
        The Parquet table.

    Raises
    ------
    CosimError
        If the FMUs are missing, the scheduler cannot be reached (or refuses this client), a worker runs another
        mwip-cosim, or the output holds a sweep with other settings.
    """
    require_extra(SWEEP, "sweep", "mwip-cosim sweep")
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
    atomic_write_json(settings_file, settings, newline=True)
    done = {(int(r["sample"]), r["controller"]) for r in rows}
    todo = [(s, c) for s in draw_samples(samples, seed, box) for c in controllers if (s["sample"], c) not in done]
    total = samples * len(controllers)
    if progress:
        progress(total - len(todo), total)
    if todo:
        from mwip_cosim.scenario import CONTROLLERS, PLANT_FMU

        bundle = FmuBundle.from_directory(fmus_dir, [PLANT_FMU, *(CONTROLLERS[c] for c in controllers)])
        with contextlib.ExitStack() as stack:
            if scheduler:
                where = f"the dask scheduler at {scheduler}"
                cluster = None
            else:
                where = "the local dask cluster"
                cluster = stack.enter_context(
                    LocalCluster(
                        n_workers=workers,
                        threads_per_worker=1,
                        processes=True,
                        host="127.0.0.1",
                        dashboard_address=None,
                    )
                )
            try:
                client = stack.enter_context(Client(scheduler or cluster, timeout=connect_timeout))
            # distributed raises TypeError for a tls:// address without a TLS configuration.
            except (OSError, TimeoutError, TypeError) as exc:
                raise CosimError(
                    f"cannot reach {where}: {exc} (a TLS scheduler needs dask's distributed.comm.tls "
                    "configuration: the CA, the client certificate and its key)"
                ) from None
            shipped = ship(client, bundle, connect_timeout)
            futures = [client.submit(run_sample, shipped, c, s, box, stop_time, step, pure=False) for s, c in todo]
            last_write = time.monotonic()
            try:
                for future in as_completed(futures):
                    rows.append(future.result())
                    if progress:
                        progress(total - len(todo) + len(rows) - len(done), total)
                    if time.monotonic() - last_write > 5.0:  # checkpoint: a killed sweep resumes from here
                        _write_table(rows, table)
                        last_write = time.monotonic()
            finally:  # the rows gathered so far, whatever stopped the sweep
                if rows:
                    _write_table(rows, table)
    _write_table(rows, table)
    return table


#: The parallel efficiency the sweep must keep on 2 workers against 1 (client and scheduler on the same cores).
EFFICIENCY_GOAL = 0.85


def sweep_efficiency(
    fmus_dir: str | Path,
    samples: int = 64,
    stop_time: float = 10.0,
    workers: int = 2,
    seed: int = 0,
    step: float = PAPER_STEP,
    box: Mapping[str, tuple[str, float, float, str]] = DEFAULT_BOX,
) -> dict:
    """The sweep's parallel efficiency: the same samples on a LocalCluster of 1 worker and of ``workers``.

    Each timing starts once the cluster's workers are up (its start is not the sweep's cost) and includes
    shipping the FMUs, every task and gathering the results; ``efficiency = T(1) / (workers T(workers))``.

    Parameters
    ----------
    fmus_dir : str or pathlib.Path
        Directory of the built FMUs.
    samples : int, optional
        Samples of the box (TSMC-NDO).
    stop_time : float, optional
        End time of each co-simulation [s].
    workers : int, optional
        Workers of the parallel run.
    seed : int, optional
        Seed of the samples.
    step : float, optional
        Communication step [s].
    box : mapping, optional
        The box.

    Returns
    -------
    dict
        ``samples``, ``stop_time_s``, ``workers``, ``wall_s`` (``{"1": ..., "<workers>": ...}``),
        ``efficiency``, ``goal`` (:data:`EFFICIENCY_GOAL`), ``met`` and ``failed`` (samples with an error).
    """
    require_extra(SWEEP, "sweep", "the sweep's efficiency (mwip-cosim bench)")
    from distributed import Client, LocalCluster

    from mwip_cosim.scenario import CONTROLLERS, PLANT_FMU

    bundle = FmuBundle.from_directory(fmus_dir, [PLANT_FMU, CONTROLLERS["tsmc-ndo"]])
    points = draw_samples(samples, seed, box)
    wall: dict[str, float] = {}
    failed = 0
    for n in sorted({1, workers}):
        with (
            LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
            ) as cluster,
            Client(cluster) as client,
        ):
            client.wait_for_workers(n)
            t0 = time.perf_counter()
            shipped = ship(client, bundle)
            futures = [
                client.submit(run_sample, shipped, "tsmc-ndo", p, box, stop_time, step, pure=False) for p in points
            ]
            rows = client.gather(futures)
            wall[str(n)] = time.perf_counter() - t0
            failed = max(failed, sum(1 for r in rows if r["error"]))
    efficiency = wall["1"] / (workers * wall[str(workers)])
    return {
        "samples": samples,
        "stop_time_s": stop_time,
        "workers": workers,
        "wall_s": wall,
        "efficiency": efficiency,
        "goal": EFFICIENCY_GOAL,
        "met": efficiency >= EFFICIENCY_GOAL,
        "failed": failed,
    }


@dataclass
class SweepSummary:
    """The sweep's results per controller: what ``report.md`` tabulates.

    Attributes
    ----------
    samples : int
        Distinct samples in the table.
    box : dict
        The sampled parameters that are columns of the table: ``(variable, low, high, unit)`` each.
    controllers : dict of str to dict
        Per controller, in table order: ``samples``, ``balanced`` (the share that did not fall or fail),
        ``median_late_max_abs_theta_b`` and ``worst_late_max_abs_theta_b`` over the balanced runs (NaN if
        none), ``assumption1_held`` (share), ``median_max_abs_u``.
    failed : int
        Rows that fell or failed.
    """

    samples: int
    box: dict[str, tuple[str, float, float, str]]
    controllers: dict[str, dict]
    failed: int

    def to_json(self) -> dict:
        """The summary as plain data.

        Returns
        -------
        dict
            The fields, the box's ranges as lists.
        """
        return asdict(self) | {"box": {k: list(v) for k, v in self.box.items()}}


def summarize(frame: pd.DataFrame, box: Mapping[str, tuple[str, float, float, str]] = DEFAULT_BOX) -> SweepSummary:
    """The per-controller success rate, precision, Assumption 1 and effort of a results table.

    Parameters
    ----------
    frame : pandas.DataFrame
        The results table (``results.parquet``).
    box : mapping, optional
        The uncertainty box.

    Returns
    -------
    SweepSummary
        The summary.
    """
    controllers = {}
    for c in dict.fromkeys(frame["controller"]):
        sub = frame[frame["controller"] == c]
        ok = sub["success"].astype(bool)
        late = sub[ok]["late_max_abs_theta_b"].dropna()
        controllers[c] = {
            "samples": len(sub),
            "balanced": float(ok.mean()),
            "median_late_max_abs_theta_b": float(late.median()) if len(late) else math.nan,
            "worst_late_max_abs_theta_b": float(late.max()) if len(late) else math.nan,
            # A sample whose run failed before the check counts as not held.
            "assumption1_held": float(sub["assumption1_held"].astype(float).fillna(0.0).mean()),
            "median_max_abs_u": float(sub["max_abs_u"].median()),
        }
    return SweepSummary(
        samples=int(frame["sample"].nunique()),
        box={n: tuple(box[n]) for n in box if n in frame.columns},
        controllers=controllers,
        failed=int((~frame["success"].astype(bool)).sum()),
    )
