"""MIT Lincoln Laboratory Bayesian-network encounter models: reading and sampling.

A model file (format in ``shared/data/encounter-models/README.md``) holds an
*initial* network (the state of the encounter at its start or at closest
approach) and a *transition* network (each time step's rates from the state at
the step before; its count line holds the tables of the ``(t+1)`` variables
only). :func:`load_model` reads one into an :class:`EncounterModel`.

Sampling (ancestral, in a topological order of the graph): variable ``i`` with
parents ``pa(i)`` draws bin ``b`` with probability ``(N_i[b, j] + alpha) / sum_b``,
``j`` the mixed-radix index of the parents' bins, first parent fastest. A parent
configuration never seen in the data (all counts zero, ``alpha = 0``) draws
uniformly. A continuous value is drawn uniformly in its bin; a rate bin that
straddles 0 gives exactly 0. A discrete variable's value is its bin number
counted from 1 (airspace class 1..4, altitude layer 1..5, ...).

Dynamic rates (interpretation of ``resample_rates``, as in the Lincoln Laboratory
sampler): at every 1 s step the transition network gives each rate's new bin;
when the bin changes the value is redrawn in the new bin, when it stays the
value is redrawn with probability ``resample_rates[i]`` and held otherwise.

Every sample takes a ``numpy.random.Generator``; the batch code seeds one per
encounter from ``SeedSequence(seed, spawn_key=(index,))`` so encounter ``i`` is the
same whatever the batch size, the worker, or the machine (PCG64 is portable).
"""

from __future__ import annotations

import bisect
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..core.errors import InputError

#: The model files shipped beside the project (read-only shared data).
MODEL_FILES = {"cor": "cor_v1.txt", "uncor": "uncor_1200code_v2p1.txt"}


def _topological(G: NDArray[np.bool_]) -> list[int]:
    n = len(G)
    indeg = G.sum(axis=0).astype(int)
    order, ready = [], [i for i in range(n) if indeg[i] == 0]
    while ready:
        i = ready.pop(0)
        order.append(i)
        for c in np.nonzero(G[i])[0]:
            indeg[c] -= 1
            if indeg[c] == 0:
                ready.append(int(c))
    if len(order) != n:
        raise ValueError("the network graph has a cycle")
    return order


@dataclass
class Network:
    """One Bayesian network: labels, graph, bin counts and count tables ``N[i]`` (r_i x q_i)."""

    labels: list[str]
    G: NDArray[np.bool_]
    r: NDArray[np.int64]
    N: list[NDArray[np.float64]]

    def __post_init__(self) -> None:
        self.parents = [np.nonzero(self.G[:, i])[0] for i in range(len(self.labels))]
        self.order = _topological(self.G)
        self.radix = [np.cumprod([1] + [int(self.r[p]) for p in pa[:-1]]).astype(np.int64) if len(pa) else
                      np.zeros(0, np.int64) for pa in self.parents]
        self.cdf: list[NDArray[np.float64]] = []
        for t in self.N:
            tot = t.sum(axis=0, keepdims=True)
            p = np.where(tot > 0, t / np.where(tot > 0, tot, 1), 1.0 / t.shape[0])
            self.cdf.append(np.cumsum(p, axis=0))
        self._pa = [pa.tolist() for pa in self.parents]
        self._rad = [rd.tolist() for rd in self.radix]
        self._cols: dict[tuple[int, int], tuple[list[float], float]] = {}

    def index(self, name: str) -> int:
        return self.labels.index(name)

    def config(self, i: int, bins: NDArray[np.int64]) -> int:
        """Parent-configuration column of variable ``i`` for the (0-based) bins of every variable."""
        pa = self.parents[i]
        return int(np.dot(bins[pa], self.radix[i])) if len(pa) else 0

    def _column(self, i: int, j: int) -> tuple[list[float], float]:
        """Column ``j`` of ``cdf[i]`` as floats and its last value (kept: draws read it often)."""
        key = (i, j)
        col = self._cols.get(key)
        if col is None:
            c = self.cdf[i][:, j]
            col = self._cols[key] = (c.tolist(), float(c[-1]))
        return col

    def probabilities(self, i: int, j: int, alpha: float = 0.0) -> NDArray[np.float64]:
        c = self.N[i][:, j] + alpha
        s = c.sum()
        return c / s if s > 0 else np.full(len(c), 1.0 / len(c))

    def draw(self, i: int, bins: NDArray[np.int64] | list[int], rng: np.random.Generator) -> int:
        """A bin of variable ``i`` given its parents' bins: the first CDF value above ``u * cdf[-1]``
        (``np.searchsorted(cdf, u * cdf[-1], side="right")`` on the cached column), at most the last."""
        pa, rad = self._pa[i], self._rad[i]
        j = sum(int(bins[p]) * r for p, r in zip(pa, rad))
        cdf, last = self._column(i, j)
        return min(bisect.bisect_right(cdf, rng.random() * last), len(cdf) - 1)


@dataclass
class EncounterModel:
    """A parsed model: initial and transition networks, bin edges, resample rates."""

    name: str
    path: Path
    initial: Network
    transition: Network
    edges: list[NDArray[np.float64] | None]
    resample: NDArray[np.float64]

    def __post_init__(self) -> None:
        base = [_base(x) for x in self.initial.labels]
        tl = self.transition.labels
        #: (transition index of X(t+1), transition index of X(t), initial index of X)
        self.dynamic = [(k, tl.index(lab.replace("(t+1)", "(t)")), base.index(_base(lab)))
                        for k, lab in enumerate(tl) if lab.endswith("(t+1)")]
        #: (transition index, initial index) of every variable known at t
        self.known = np.array([(k, base.index(_base(lab))) for k, lab in enumerate(tl)
                               if not lab.endswith("(t+1)")], dtype=np.int64)
        order = self.transition.order
        self.dynamic.sort(key=lambda d: order.index(d[0]))

    def var(self, name: str) -> int:
        """Index of an initial variable by its label (e.g. ``"v_1"``, ``"\\dot h"``)."""
        return self.initial.index(name)

    def sample_bins(self, rng: np.random.Generator, evidence: dict[int, int] | None = None) -> NDArray[np.int64]:
        """Bins (0-based) of every initial variable; ``evidence`` clamps root-side variables.

        Clamping is exact conditioning only for variables whose parents are all clamped too
        (the roots and their descendants in order, e.g. G, A, L of the uncorrelated model).
        """
        bins = np.zeros(len(self.initial.labels), np.int64)
        ev = evidence or {}
        for i in self.initial.order:
            bins[i] = ev[i] if i in ev else self.initial.draw(i, bins, rng)
        return bins

    def sample_bins_batch(self, rng: np.random.Generator, k: int) -> NDArray[np.int64]:
        """(k, n) bins of ``k`` independent samples, drawn variable by variable (vectorised)."""
        net = self.initial
        bins = np.zeros((k, len(net.labels)), np.int64)
        for i in net.order:
            pa = net.parents[i]
            cfg = bins[:, pa] @ net.radix[i] if len(pa) else np.zeros(k, np.int64)
            cdf = net.cdf[i][:, cfg]  # (r_i, k)
            u = rng.random(k) * cdf[-1]
            bins[:, i] = np.minimum((cdf <= u).sum(axis=0), net.r[i] - 1)
        return bins

    def value(self, i: int, b: int, rng: np.random.Generator) -> float:
        """Continuous value of bin ``b`` of initial variable ``i`` (bin number from 1 if discrete)."""
        e = self.edges[i]
        if e is None:
            return float(b + 1)
        lo, hi = float(e[b]), float(e[b + 1])
        if lo < 0 < hi:
            return 0.0
        return float(lo + (hi - lo) * rng.random())

    def step_rates(self, bins: NDArray[np.int64], values: NDArray[np.float64], rng: np.random.Generator) -> None:
        """Advance the dynamic rates by one step, in place (bins and values of the initial variables)."""
        tn = self.transition
        tb = np.zeros(len(tn.labels), np.int64)
        tb[self.known[:, 0]] = bins[self.known[:, 1]]
        for k, _kt, i in self.dynamic:
            tb[k] = tn.draw(k, tb, rng)
        for k, _kt, i in self.dynamic:
            nb = int(tb[k])
            if nb != bins[i] or rng.random() < self.resample[i]:
                values[i] = self.value(i, nb, rng)
            bins[i] = nb


def _base(label: str) -> str:
    return label.replace("(t+1)", "").replace("(t)", "").strip()


def _sections(text: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    cur = None
    for line in text.splitlines():
        if line.startswith("#"):
            cur = line[1:].strip()
            out[cur] = []
        elif line.strip() and cur is not None:
            out[cur].append(line.strip())
    return out


def _network(sec: dict[str, list[str]], part: str, path: Path) -> Network:
    try:
        labels = [s.strip().strip('"') for s in sec[f"labels_{part}"][0].split(",")]
        G = np.array([[int(x) for x in row.split()] for row in sec[f"G_{part}"]], dtype=bool)
        r = np.array([int(x) for x in sec[f"r_{part}"][0].split()], dtype=np.int64)
        flat = np.array(sec[f"N_{part}"][0].split(), dtype=float)
    except (KeyError, IndexError, ValueError) as e:
        raise InputError(f"{path}: section of the {part} network missing or malformed ({e})") from None
    n = len(labels)
    if G.shape != (n, n) or len(r) != n:
        raise InputError(f"{path}: {part} network: {n} labels but G is {G.shape} and r has {len(r)}")
    tables, off = [], 0
    for i in range(n):
        q = int(np.prod([r[p] for p in np.nonzero(G[:, i])[0]]))
        if part == "transition" and not labels[i].endswith("(t+1)"):
            tables.append(np.ones((int(r[i]), q)))  # the file holds counts of the (t+1) variables only
            continue
        size = int(r[i]) * q
        if off + size > len(flat):
            raise InputError(f"{path}: {part} network: counts end at variable {labels[i]!r}")
        tables.append(flat[off:off + size].reshape(q, int(r[i])).T.copy())
        off += size
    if off != len(flat):
        raise InputError(f"{path}: {part} network: {len(flat) - off} counts left over")
    return Network(labels, G, r, tables)


def load_model(name_or_path: str | Path, folder: str | Path | None = None) -> EncounterModel:
    """Read a model by short name (``cor``, ``uncor``) or by path.

    Raises
    ------
    InputError
        Missing file or malformed content, naming the file.
    """
    s = str(name_or_path)
    if s in MODEL_FILES:
        path = Path(folder or default_folder()) / MODEL_FILES[s]
        name = s
    else:
        path, name = Path(s), Path(s).stem
    try:
        text = path.read_text()
    except OSError as e:
        raise InputError(f"{path}: cannot read encounter model ({e.strerror})") from None
    sec = _sections(text)
    ini, tra = _network(sec, "initial", path), _network(sec, "transition", path)
    try:
        edge_rows = sec["boundaries"]
        resample = np.array(sec["resample_rates"][0].split(), dtype=float)
    except (KeyError, IndexError, ValueError):
        raise InputError(f"{path}: boundaries or resample_rates missing or malformed") from None
    edges: list[NDArray[np.float64] | None] = []
    for i, row in enumerate(edge_rows):
        if row.strip() == "*":
            edges.append(None)
            continue
        e = np.array(row.split(), dtype=float)
        if len(e) != ini.r[i] + 1 or np.any(np.diff(e) <= 0):
            raise InputError(f"{path}: boundaries of {ini.labels[i]!r}: need {ini.r[i] + 1} increasing edges")
        edges.append(e)
    if len(edges) != len(ini.labels) or len(resample) != len(ini.labels):
        raise InputError(f"{path}: boundaries/resample_rates: one entry per initial variable needed")
    return EncounterModel(name, path, ini, tra, edges, resample)


def default_folder() -> Path:
    """``$SAA_ENCOUNTER_MODELS`` or the shared data folder next to the checkout."""
    import os

    env = os.environ.get("SAA_ENCOUNTER_MODELS")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for up in here.parents:
        cand = up / "shared" / "data" / "encounter-models"
        if cand.is_dir():
            return cand
    return Path("/work/shared/data/encounter-models")


def label_key(label: str) -> str:
    """A plain key for a label: ``"\\dot h_1" -> "hdot_1"``, ``"\\chi" -> "chi"``."""
    s = re.sub(r"\\dot\s*\\?([a-z]+)", r"\1dot", label)
    return s.replace("\\", "").replace(" ", "")
