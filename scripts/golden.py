#!/usr/bin/env python3
"""Fingerprints of what ``saa`` computes, to show that a change leaves its results the same to the bit.

``golden.py record FILE`` runs ``saa demo``, ``saa scenarios --mode pipeline`` and ``saa detect`` on
five real clips of ``../shared/data/real`` (the video profile, as a user would) and writes one
SHA-256 per output file; ``golden.py check FILE`` runs them again and lists every file whose
fingerprint differs (exit 1 if any). Columns that hold wall-clock time (``ms``, ``wall_s``, ``fps``),
JSON, text and video files (timings, versions) and the report's picture (it prints the
frame rate) are left out of the fingerprint; everything else counts, the
simulated flight's frames and truth included.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "data" / "real" / "halmstad_drone_detection"
CLIPS = ["Video_V/V_AIRPLANE_001.mp4", "Video_V/V_HELICOPTER_003.mp4", "Video_V/V_DRONE_002.mp4",
         "Video_V/V_BIRD_002.mp4", "Video_IR/IR_DRONE_003.mp4"]
TIME_COLUMNS = {"ms", "wall_s", "fps", "seconds", "elapsed_s"}
SKIP_SUFFIXES = {".json", ".html", ".txt", ".log", ".mp4", ".mkv", ".toml"}
SKIP_NAMES = {"report.png"}          # the report prints the measured frame rate


def _saa() -> str:
    exe = Path(sys.executable).with_name("saa")
    return str(exe) if exe.exists() else "saa"


def _csv_digest(path: Path) -> str:
    rows = list(csv.reader(io.StringIO(path.read_text())))
    if not rows:
        return hashlib.sha256(b"").hexdigest()
    keep = [i for i, c in enumerate(rows[0]) if c not in TIME_COLUMNS and not c.endswith("_ms")]
    h = hashlib.sha256()
    for r in rows:
        h.update(("\x1f".join(r[i] for i in keep if i < len(r)) + "\n").encode())
    return h.hexdigest()


def fingerprints(root: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    for p in sorted(root.rglob("*")):
        if not p.is_file() or p.suffix in SKIP_SUFFIXES or p.name in SKIP_NAMES:
            continue
        rel = str(p.relative_to(root))
        out[rel] = _csv_digest(p) if p.suffix == ".csv" else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def run_all(work: Path) -> dict[str, str]:
    env = dict(os.environ, PYTHONHASHSEED="0")
    cmds = [[_saa(), "demo", "--out", str(work / "demo")],
            [_saa(), "scenarios", "--mode", "pipeline", "--quiet", "--out", str(work / "scenarios")]]
    for clip in CLIPS:
        src = REAL / clip
        if not src.exists():
            print(f"golden: {src}: missing, skipped", file=sys.stderr)
            continue
        cmds.append([_saa(), "detect", str(src), "--quiet", "--out", str(work / "clips" / Path(clip).stem)])
    for c in cmds:
        print("golden: " + " ".join(c[1:]), file=sys.stderr, flush=True)
        subprocess.run(c, check=True, env=env, stdout=subprocess.DEVNULL)
    return fingerprints(work)


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("record", "check"):
        print("usage: golden.py record|check FILE", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="saa-golden-") as tmp:
        now = run_all(Path(tmp))
    path = Path(argv[1])
    if argv[0] == "record":
        path.write_text(json.dumps(now, indent=1, sort_keys=True) + "\n")
        print(f"golden: {len(now)} fingerprints written to {path}")
        return 0
    ref = json.loads(path.read_text())
    bad = sorted(k for k in set(ref) | set(now) if ref.get(k) != now.get(k))
    for k in bad:
        print(f"differs: {k}")
    print(f"golden: {len(ref) - len([k for k in bad if k in ref])} of {len(ref)} files identical")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
