"""The YAML campaign spec: parsing with line numbers, validation, and the parsed :class:`Spec`.

Every error is a :class:`SpecError` naming the file, the line and the key. Nothing is written
anywhere before a spec has been validated whole.
"""
from __future__ import annotations

import hashlib
import math
import os
import re
from dataclasses import dataclass

import yaml

import sim


class SpecError(ValueError):
    """A campaign spec that cannot be run; the message names the file, line and key."""


@dataclass(frozen=True)
class Spec:
    """A validated campaign spec.

    Attributes
    ----------
    path : absolute path of the spec file; ``output`` is resolved relative to its folder.
    text : the spec file's text, stored in the campaign file as provenance.
    name, output, seed : campaign name, absolute output path, master seed.
    disorder : the threshold distribution (``sim.Disorder``); ``rho``, ``sigma0`` and
        ``distribution`` read it.
    gammas : sorted tuple of the gamma values; Ls : sorted tuple of the sizes.
    realizations : realizations per (gamma, L), numbered 0 .. realizations-1 (with a count per
        L, the largest; :meth:`realizations_at` gives each L's).
    realizations_by_L : the count of each L of ``Ls`` when the spec gives one per L, else ().
    maps : broken-fiber maps kept per (gamma, L): those of realizations 0 .. maps-1.
    stress : whether the avalanche-stress sequence of every task is kept.
    method : the simulator's algorithm, "auto", "direct" or "fast" (``sim.simulate``). Not
        part of the meaning: the methods agree up to floating-point rounding, and every
        result row records the one that made it.
    """

    path: str
    text: str
    name: str
    output: str
    seed: int
    disorder: sim.Disorder
    gammas: tuple
    Ls: tuple
    realizations: int
    maps: int
    stress: bool
    method: str = "auto"
    realizations_by_L: tuple = ()

    @property
    def rho(self) -> float:
        return self.disorder.rho

    @property
    def sigma0(self) -> float:
        return self.disorder.sigma0

    @property
    def distribution(self) -> str:
        return self.disorder.distribution

    def realizations_at(self, L) -> int:
        """The number of realizations of size L (for every gamma)."""
        if self.realizations_by_L:
            return self.realizations_by_L[self.Ls.index(L)]
        return self.realizations

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.text.encode()).hexdigest()

    def meaning(self) -> dict:
        """What a finished task's result depends on besides (gamma, L, realization).

        A campaign file refuses a spec whose meaning differs from its own.
        """
        params = self.disorder.params()
        dist = params.pop("distribution")
        # Weibull keeps the order and keys of the files made before uniform thresholds existed.
        return {"seed": self.seed, **params, "distribution": dist, "maps": self.maps,
                "stress": self.stress}


_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
_SCIENTIFIC = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$")
MAX_GAMMAS = 100_000
MAX_L = 16_385            # the kernel table of L = 16385 alone is 4 GiB
MAX_TASKS = 10_000_000


def canonical_gamma(g: float) -> float:
    """gamma rounded to 10 decimals, so that 1.6 + 6*0.1 is the same task as 2.2."""
    return round(float(g), 10) + 0.0


class _Reader:
    """Walks the composed YAML tree of one file, so every error can name its line."""

    def __init__(self, path):
        self.path = path
        self._loader = yaml.SafeLoader("")

    def fail(self, node, key, msg):
        msg = " ".join(str(msg).split())          # always one line
        raise SpecError(f"{self.path}:{node.start_mark.line + 1}: {key}: {msg}")

    def scalar(self, node, key):
        if not isinstance(node, yaml.ScalarNode):
            kind = "list" if isinstance(node, yaml.SequenceNode) else "mapping"
            self.fail(node, key, f"expected a single value, got a {kind}")
        try:
            return self._loader.construct_object(node)
        except yaml.YAMLError as exc:
            self.fail(node, key, f"cannot read the value {node.value!r} "
                                 f"({getattr(exc, 'problem', None) or exc})")

    def choice(self, node, key, options):
        """A scalar that must be one of ``options``."""
        value = self.scalar(node, key)
        if value not in options:
            self.fail(node, key, f"expected one of {', '.join(options)}, got {value!r}")
        return value

    def number(self, node, key, *, integer=False, minimum=None, strict=False, maximum=None):
        v = self.scalar(node, key)
        if isinstance(v, str) and node.style is None and _SCIENTIFIC.match(v):
            v = float(v)          # YAML 1.1 reads an unquoted 1e-3 as a string
        if isinstance(v, bool) or not isinstance(v, int if integer else (int, float)):
            self.fail(node, key, f"expected {'an integer' if integer else 'a number'}, got {v!r}")
        if not math.isfinite(v):
            self.fail(node, key, f"must be finite, got {v!r}")
        if minimum is not None and (v <= minimum if strict else v < minimum):
            self.fail(node, key, f"must be {'>' if strict else '>='} {minimum}, got {v!r}")
        if maximum is not None and v > maximum:
            self.fail(node, key, f"must be <= {maximum}, got {v!r}")
        return v

    def mapping(self, node, key, allowed, required=()):
        """{name: value node} of a mapping node, refusing unknown, repeated or missing keys."""
        if not isinstance(node, yaml.MappingNode):
            self.fail(node, key or "spec", "expected a mapping (key: value lines)")
        out = {}
        for knode, vnode in node.value:
            name = knode.value
            full = f"{key}.{name}" if key else name
            if name not in allowed:
                self.fail(knode, full, f"unknown key (allowed here: {', '.join(allowed)})")
            if name in out:
                self.fail(knode, full, "given twice")
            out[name] = vnode
        for name in required:
            if name not in out:
                self.fail(node, f"{key}.{name}" if key else name, "missing (required)")
        return out

    def distinct(self, node, key, values):
        dup = sorted({v for v in values if values.count(v) > 1})
        if dup:
            self.fail(node, key, f"repeated value(s) {dup}")
        return tuple(sorted(values))

    def gammas(self, node):
        key = "grid.gamma"
        if isinstance(node, yaml.SequenceNode) and node.value:
            values = [self.number(n, key, minimum=0.0) for n in node.value]
        elif isinstance(node, yaml.MappingNode):
            m = self.mapping(node, key, ("start", "stop", "step"), ("start", "stop", "step"))
            start = self.number(m["start"], f"{key}.start", minimum=0.0)
            stop = self.number(m["stop"], f"{key}.stop", minimum=0.0)
            step = self.number(m["step"], f"{key}.step", minimum=0.0, strict=True)
            if stop < start:
                self.fail(m["stop"], f"{key}.stop", f"must be >= start ({start}), got {stop}")
            n = int(math.floor((stop - start) / step + 1e-9)) + 1
            if n > MAX_GAMMAS:
                self.fail(m["step"], f"{key}.step", f"gives {n} gamma values (at most "
                                                    f"{MAX_GAMMAS}); use a larger step")
            values = [start + k * step for k in range(n)]
        else:
            self.fail(node, key, "expected a non-empty list of values or {start, stop, step}")
        return self.distinct(node, key, [canonical_gamma(g) for g in values])

    def sizes(self, node):
        key = "grid.L"
        if not isinstance(node, yaml.SequenceNode) or not node.value:
            self.fail(node, key, "expected a non-empty list of sizes, e.g. [33, 65]")
        return self.distinct(node, key, [self.number(n, key, integer=True, minimum=2,
                                                     maximum=MAX_L) for n in node.value])

    def realizations(self, node, Ls):
        """(count, per-L counts): one count for every L, or ``{L: count}`` naming every L of
        ``grid.L`` (then the count is the largest and the per-L tuple follows ``Ls``)."""
        key = "grid.realizations"
        if not isinstance(node, yaml.MappingNode):
            return self.number(node, key, integer=True, minimum=1, maximum=MAX_TASKS), ()
        counts = {}
        for knode, vnode in node.value:
            L = self.number(knode, key, integer=True)
            if L not in Ls:
                self.fail(knode, f"{key}.{L}", f"L = {L} is not in grid.L {list(Ls)}")
            if L in counts:
                self.fail(knode, f"{key}.{L}", "given twice")
            counts[L] = self.number(vnode, f"{key}.{L}", integer=True, minimum=1,
                                    maximum=MAX_TASKS)
        missing = [L for L in Ls if L not in counts]
        if missing:
            self.fail(node, key, f"no count for L = {', '.join(map(str, missing))} (give one "
                                 "per size of grid.L, or one number for all)")
        by_L = tuple(int(counts[L]) for L in Ls)
        return max(by_L), by_L


def _model(rd, node):
    """The ``model:`` mapping as a sim.Disorder; each error names its key and line."""
    keys = ("distribution",) + tuple(k for d in sim.DISTRIBUTIONS
                                     for k in sim.disorder.PARAMETERS[d])
    m = rd.mapping(node, "model", keys)
    distribution = "weibull"
    if "distribution" in m:
        distribution = rd.choice(m["distribution"], "model.distribution", sim.DISTRIBUTIONS)
    own = sim.disorder.PARAMETERS[distribution]
    params = {}
    for key in keys[1:]:
        if key not in m:
            continue
        if key not in own:
            other = next(d for d in sim.DISTRIBUTIONS if key in sim.disorder.PARAMETERS[d])
            rd.fail(m[key], f"model.{key}", f"is a parameter of distribution {other}, not of "
                                            f"{distribution} (its parameters: {', '.join(own)})")
        positive = key in ("rho", "sigma0")
        params[key] = float(rd.number(m[key], f"model.{key}", minimum=0.0, strict=positive))
    try:
        return sim.Disorder(distribution, **params)
    except sim.DisorderError as exc:
        rd.fail(m.get(exc.key, node), f"model.{exc.key}", str(exc))


def parse_spec(text: str, path: str = "<spec>") -> Spec:
    """Validate a spec's text; ``path`` names it in errors and anchors ``output``."""
    try:
        root = yaml.compose(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or exc
        if isinstance(exc, yaml.reader.ReaderError):     # a character YAML does not allow
            mark = None
            line = text[:exc.position].count("\n") + 1
            problem = f"character {exc.character!r} is not allowed in YAML"
        else:
            line = mark.line + 1 if mark else None
        where = f":{line}" if line else ""
        raise SpecError(f"{path}{where}: not valid YAML: {' '.join(str(problem).split())}") \
            from None
    if root is None:
        raise SpecError(f"{path}: the spec is empty")
    rd = _Reader(path)
    top = rd.mapping(root, "", ("name", "output", "seed", "model", "grid", "record", "method"),
                     ("name", "output", "seed", "grid"))
    name = rd.scalar(top["name"], "name")
    if not isinstance(name, str) or not _NAME.match(name):
        rd.fail(top["name"], "name", f"expected a word of letters, digits, _ . + -, got {name!r}")
    output = rd.scalar(top["output"], "output")
    if not isinstance(output, str) or not output.endswith((".h5", ".hdf5")):
        rd.fail(top["output"], "output", f"expected a .h5 or .hdf5 file name, got {output!r}")
    seed = rd.number(top["seed"], "seed", integer=True, minimum=0, maximum=2**63 - 1)

    disorder = sim.Disorder()
    if "model" in top:
        disorder = _model(rd, top["model"])

    g = rd.mapping(top["grid"], "grid", ("gamma", "L", "realizations"),
                   ("gamma", "L", "realizations"))
    gammas = rd.gammas(g["gamma"])
    Ls = rd.sizes(g["L"])
    too_large = [x for x in gammas if x > sim.max_gamma(Ls[-1])]
    if too_large:
        rd.fail(g["gamma"], "grid.gamma",
                f"{too_large[0]} is too large for L = {Ls[-1]}: r^-gamma would underflow "
                f"double precision (at most {sim.max_gamma(Ls[-1]):.1f})")
    realizations, by_L = rd.realizations(g["realizations"], Ls)
    n_tasks = len(gammas) * (sum(by_L) if by_L else len(Ls) * realizations)
    if n_tasks > MAX_TASKS:
        rd.fail(g["realizations"], "grid", f"{n_tasks} tasks is more than one campaign file "
                                           f"holds ({MAX_TASKS}); split the campaign")
    fewest = min(by_L) if by_L else realizations

    maps, stress = 0, True
    if "record" in top:
        r = rd.mapping(top["record"], "record", ("maps", "stress"))
        if "maps" in r:
            maps = rd.number(r["maps"], "record.maps", integer=True, minimum=0)
            if maps > fewest:
                rd.fail(r["maps"], "record.maps",
                        f"asks for {maps} maps but there are only {fewest} realizations"
                        + (" at some L" if by_L else ""))
        if "stress" in r:
            stress = rd.scalar(r["stress"], "record.stress")
            if not isinstance(stress, bool):
                rd.fail(r["stress"], "record.stress", f"expected true or false, got {stress!r}")

    method = "auto"
    if "method" in top:
        method = rd.choice(top["method"], "method", sim.METHODS)

    anchored = path != "<spec>"
    folder = os.path.dirname(os.path.abspath(path)) if anchored else os.getcwd()
    return Spec(path=os.path.abspath(path) if anchored else path, text=text,
                name=name, output=os.path.normpath(os.path.join(folder, output)),
                seed=seed, disorder=disorder,
                gammas=gammas, Ls=Ls, realizations=realizations, maps=maps, stress=stress,
                method=method, realizations_by_L=by_L)


def load_spec(path: str) -> Spec:
    """Read and validate a spec file."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise SpecError(f"{path}: cannot read the spec: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise SpecError(f"{path}:{line}: not UTF-8 text (byte 0x{raw[exc.start]:02x}); save "
                        "the spec as UTF-8") from None
    return parse_spec(text, path)
