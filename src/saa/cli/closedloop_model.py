"""``saa closedloop --model cor|uncor``: encounter-model batches on the executor (see closedloop.py)."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from importlib import resources
from pathlib import Path
from typing import Any

from ..core.errors import InputError
from ..io.atomic import write_json


def default_sensor_model() -> dict[str, Any]:
    """The sensor model shipped in ``saa/data/sensor_model.json`` (fitted by ``saa sensor-model``)."""
    return json.loads(resources.files("saa").joinpath("data/sensor_model.json").read_text())


def read_sensor_model(path: str | None) -> dict[str, Any]:
    if path is None:
        return default_sensor_model()["lenses"]
    try:
        d = json.loads(Path(path).read_text())
        return dict(d["lenses"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise InputError(f"{path}: not a sensor model written by saa sensor-model ({e})") from None


def check_common(args: argparse.Namespace) -> Path:
    from ..core.camera import LENSES

    if args.n < 1:
        raise InputError(f"--n: must be >= 1, got {args.n}")
    if args.workers < 1:
        raise InputError(f"--workers: must be >= 1, got {args.workers}")
    if not 1 <= args.cameras <= 7:
        raise InputError(f"--cameras: must be 1 to 7, got {args.cameras}")
    if args.lens not in LENSES:
        raise InputError(f"--lens: unknown lens {args.lens!r} (known: {', '.join(LENSES)})")
    if args.fps is not None and not 0 < args.fps <= 120:
        raise InputError(f"--fps: must be in (0, 120], got {args.fps}")
    if args.seed < 0:
        raise InputError(f"--seed: must be >= 0, got {args.seed}")
    for name, hi in (("hmd_max_ft", 100000.0), ("vmd_max_ft", 10000.0)):
        v = getattr(args, name)
        if not 0 < v <= hi:
            raise InputError(f"--{name.replace('_', '-')}: must be in (0, {hi:.0f}] feet, got {v:g}")
    if args.chunk < 0:
        raise InputError(f"--chunk: must be >= 1 (or 0: automatic), got {args.chunk}")
    if args.compare is not None and not (Path(args.compare) / "table.csv").is_file():
        raise InputError(f"{Path(args.compare) / 'table.csv'}: no such file (--compare takes the --out folder "
                         "of another saa closedloop --model run)")
    if args.scheduler is not None:
        check_scheduler(args.scheduler)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    if args.dynamics == "jsbsim":
        from ..sim.jsbsim_ownship import available

        if not available():
            raise InputError("--dynamics jsbsim: the jsbsim package is not installed (pip install jsbsim)")
    return out


def check_scheduler(address: str, timeout_s: float = 5.0) -> None:
    """Fail with one line unless ``address`` (``tcp://HOST:PORT``) accepts a connection: a run
    on an unreachable cluster stops before it writes anything."""
    import socket
    from urllib.parse import urlsplit

    if not address.startswith(("tcp://", "tls://", "inproc://")):
        raise InputError(f"--scheduler: expected tcp://HOST:PORT, got {address!r}")
    if address.startswith("inproc://"):
        return
    try:
        u = urlsplit(address)
        host, port = u.hostname, u.port
    except ValueError:
        host, port = None, None
    if not host or port is None:
        raise InputError(f"--scheduler: expected tcp://HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as e:
        raise InputError(f"--scheduler {address}: no Dask scheduler answers there "
                         f"({e.strerror or e}); start one with dask scheduler / dask worker") from None


def run_model_cli(args: argparse.Namespace) -> int:
    from ..pipeline.config import load_config
    from ..sim.closedloop_metrics import breakdown, format_model_table, model_summary
    from ..sim.closedloop_model import COLUMNS, BatchOptions, fly_chunk
    from ..sim.executor import RowJournal, chunks, run_tasks

    out = check_common(args)
    sensor = read_sensor_model(args.sensor_model) if args.fidelity == "fast" else {}
    if args.fidelity == "fast" and args.lens not in sensor:
        raise InputError(f"--sensor-model: no model for lens {args.lens!r} (has {', '.join(sensor)})")
    cfg = load_config(args.config)
    fps = args.fps or (15.0 if args.fidelity == "full" else 5.0)
    opts = BatchOptions(model=args.model, seed=args.seed, fidelity=args.fidelity, dynamics=args.dynamics,
                        lens=args.lens, fps=fps, nmac_risk=not args.all_encounters, hmd_max_ft=args.hmd_max_ft,
                        vmd_max_ft=args.vmd_max_ft, sensor=sensor, config=cfg,
                        cameras=args.cameras)
    meta = {k: v for k, v in vars(opts).items() if k not in ("config", "sensor")}
    meta_path = out / "options.json"
    if meta_path.exists():
        from ..io.table import read_json_object

        if read_json_object(meta_path) != meta:
            raise InputError(f"{out}: holds a run with other options ({meta_path}); use another --out")
    out.mkdir(parents=True, exist_ok=True)
    journal = RowJournal(out / "encounters.csv", COLUMNS)
    write_json(meta_path, meta)
    todo = [i for i in range(args.n) if i not in journal.done()]
    size = args.chunk or max(1, min(200, math.ceil(len(todo) / (8 * args.workers)))) if todo else 1
    jobs = [(opts, c) for c in chunks(todo, size)]
    t0, busy, cpu, done = time.perf_counter(), [0.0], [0.0], [args.n - len(todo)]

    def on_result(res: tuple[list[dict[str, Any]], float, float]) -> None:
        journal.add(res[0])
        busy[0] += res[1]
        cpu[0] += res[2]
        done[0] += len(res[0])
        print(f"\r{done[0]}/{args.n} encounters", end="", file=sys.stderr, flush=True)

    try:
        run_tasks(fly_chunk, jobs, workers=args.workers, scheduler=args.scheduler, on_result=on_result)
    finally:
        journal.close()
        print(file=sys.stderr)
    wall = time.perf_counter() - t0
    rows = [r for r in journal.sorted_rows() if int(r["index"]) < args.n]
    _write_table(out / "table.csv", rows, COLUMNS)
    summary = model_summary(rows)
    parts = breakdown(rows)
    result = dict(summary)
    result.update({
        "breakdown": parts, "options": meta, "command": "saa " + " ".join(sys.argv[1:]),
        "wall_s": round(wall, 1), "flown_now": len(todo), "task_busy_s": round(busy[0], 1),
        "task_cpu_s": round(cpu[0], 1),
        "cpu_s_per_encounter": round(cpu[0] / len(todo), 4) if todo else None,
        "encounters_per_s": round(len(todo) / wall, 3) if todo and wall > 0 else None,
        "workers": args.workers, "scheduler": args.scheduler, "cpu_count": os.cpu_count(),
        "sensor_model": sensor.get(args.lens), "definitions": DEFINITIONS,
    })
    if args.compare:
        result["agreement"] = _agreement(rows, Path(args.compare))
    write_json(out / "closedloop.json", result)
    if not args.no_plots and rows:
        from ..sim.closedloop_plots import plot_model_rows

        plot_model_rows(rows, str(out / "miss_distance.png"),
                        f"{args.model}, {args.fidelity}, {args.dynamics}, seed {args.seed}"
                        + (f", {args.cameras} cameras" if args.cameras > 1 else ""))
    print(format_model_table(summary, parts))
    if args.compare:
        print(format_agreement(result["agreement"], args.compare))
    rr, ci = summary["risk_ratio"], summary["risk_ratio_ci"]
    print(f"{len(rows)} encounters ({args.model}, {args.fidelity}, {args.dynamics}): risk ratio "
          f"{'n/a' if rr != rr else f'{rr:.3f} ({ci[0]:.3f}-{ci[1]:.3f})'}, induced NMAC {summary['induced_nmac']}; "
          f"{len(todo)} flown in {wall:.0f} s")
    print(f"wrote {out / 'closedloop.json'}")
    return 0


def _agreement(rows: list[dict[str, Any]], ref_dir: Path) -> dict[str, Any]:
    import csv

    from ..sim.closedloop_metrics import agreement

    try:
        with open(ref_dir / "table.csv", newline="") as f:
            ref = list(csv.DictReader(f))
    except OSError as e:
        raise InputError(f"{ref_dir / 'table.csv'}: cannot read ({e.strerror})") from None
    return agreement(rows, ref)


def format_agreement(a: dict[str, Any], ref: str) -> str:
    lines = [f"agreement with {ref} over {a['encounters']} encounters (this / reference):",
             "| outcome | yes/yes | yes/no | no/yes | no/no | agree |", "|---|---|---|---|---|---|"]
    for k in ("nmac_with", "lowc_with", "alerted"):
        t = a[k]
        lines.append(f"| {k} | {t['this_yes_ref_yes']} | {t['this_yes_ref_no']} | {t['this_no_ref_yes']} | "
                     f"{t['this_no_ref_no']} | {t['agree']:.2f} |")
    return "\n".join(lines)


def _write_table(path: Path, rows: list[dict[str, Any]], columns: list[str]) -> None:
    import csv

    from ..io.atomic import AtomicFile

    with AtomicFile(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


DEFINITIONS = {
    "nmac": "horizontal < 500 ft (152.4 m) AND vertical < 100 ft (30.48 m) at some instant",
    "lowc": "horizontal < 2000 ft (609.6 m) AND vertical < 250 ft (76.2 m) at some instant",
    "risk_ratio": "P(NMAC with avoidance) / P(NMAC without), same encounters, weighted by 'weight'",
    "risk_ratio_ci": "Wilson 95 % interval of nmac_with_count / nmac_without_count (unweighted), "
                     "percentile bootstrap of the weighted ratio otherwise",
    "induced_nmac": "encounters that are an NMAC with avoidance and not without",
    "alert_before_pilot_response": "fraction of alerted encounters whose first command came >= 12.5 s before CPA",
    "nmac_with": "weighted rate; *_count is the count",
}
