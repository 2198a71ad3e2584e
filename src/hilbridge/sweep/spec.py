"""Sweep specs: parse a TOML spec, expand it into rows, validate every row before any run.

A spec::

    [sweep]
    mode = "sim"              # "sim" (offline simulator) or "hil" (lockstep HIL, virtual bus)
    duration = 30.0           # simulated s per run
    t_ss = 10.0               # start of the steady-state window of the metrics (s)
    seeds = 20                # N -> seeds 0..N-1, or an explicit list [3, 7, 11]
    seed_keys = ["noise.seed"]    # config keys that take the row's seed
    random_seed = 0           # base of the per-row random draws
    converge_tol = 0.05       # m: time to converge = when the error stays below this
    config = "base.toml"      # optional base configuration, relative to the spec
    output = "hilbridge-out/sweep/NAME.parquet"   # default; ".csv" writes CSV

    [set]                     # fixed overrides on every row
    "noise.sigma" = 0.01

    [grid]                    # Cartesian product (or several [[grid]] blocks: their union)
    "controller.controller" = ["smc", "dfl", "pid"]
    "drive.tau_speed" = [0.05, 0.1, 0.2]

    [random]                  # drawn for every row from its seed
    "model_error.wheel_radius_error" = { normal = [0.0, 0.02], size = 4 }

Keys are the dotted names of ``--set``; nested tables (``[grid.drive] tau_speed = [...]``)
are the same keys; the grid key ``"sweep.mode" = ["sim", "hil"]`` runs each row both ways.
A grid key naming several keys, ``"smc.k1, smc.k2" = [[1, 1], [3, 3]]``,
moves them together (one axis, not a product). A distribution is a table with one of
``normal = [mean, sigma]``, ``uniform = [lo, hi]``, ``loguniform = [lo, hi]``,
``choice = [a, b, ...]`` and optionally
``size = N`` (an array of N draws, e.g. one per wheel); it may also be a grid value (levels
of a random spread). A draw depends only on ``random_seed``, the key and the row's seed, not
on the grid point: every controller meets the same robots (common random numbers), and the
rows do not depend on scheduling.

A row's identity (``row_id``) is a hash of its run settings and of every configuration
value off its default (:func:`row_identity`), so re-running a spec skips the rows already
in the results, an extended spec runs only its new rows, and two blocks that reach the same
configuration (a zero-error baseline) share one run.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import os
import tomllib
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hilbridge.config import Config, ConfigError, apply_overrides, load_config, to_mapping

__all__ = [
    "Dist",
    "Row",
    "SweepSpec",
    "SpecError",
    "load_spec",
    "parse_spec",
    "row_identity",
    "MODES",
]

MODES = ("sim", "hil")
#: a grid axis over the run mode: the same rows offline and in the HIL loop
MODE_KEY = "sweep.mode"
DIST_KINDS = ("normal", "uniform", "loguniform", "choice")
_SWEEP_KEYS = (
    "mode",
    "duration",
    "t_ss",
    "seeds",
    "seed_keys",
    "random_seed",
    "converge_tol",
    "config",
    "output",
)
_TOP_KEYS = ("sweep", "set", "grid", "random")


class SpecError(ConfigError):
    """A sweep spec that cannot be run; the message starts with the file and the field."""


def _err(field: str, message: str) -> SpecError:
    return SpecError(field, message)


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


@dataclass(frozen=True)
class Dist:
    """A distribution of a swept value, drawn per row.

    Attributes
    ----------
    kind : {"normal", "uniform", "loguniform", "choice"}
    args : tuple
        ``(mean, sigma)``, ``(lo, hi)``, ``(lo, hi)`` or the options.
    size : int or None
        None: one scalar; N: an array of N independent draws.
    """

    kind: str
    args: tuple[Any, ...]
    size: int | None = None

    @classmethod
    def parse(cls, table: Mapping[str, Any], path: str) -> Dist:
        kinds = [k for k in table if k in DIST_KINDS]
        extra = [k for k in table if k not in (*DIST_KINDS, "size")]
        if len(kinds) != 1 or extra:
            raise _err(
                path,
                "a distribution is one of normal = [mean, sigma], uniform = [lo, hi], "
                f"loguniform = [lo, hi], choice = [...] (+ size = N); got {dict(table)!r}",
            )
        kind = kinds[0]
        raw = table[kind]
        if not isinstance(raw, list) or not raw:
            raise _err(f"{path}.{kind}", f"expected a non-empty array, got {raw!r}")
        if kind != "choice":
            if len(raw) != 2 or not all(_is_number(v) and math.isfinite(v) for v in raw):
                raise _err(f"{path}.{kind}", f"expected two finite numbers, got {raw!r}")
            a, b = float(raw[0]), float(raw[1])
            if kind == "normal" and b < 0:
                raise _err(f"{path}.normal", f"sigma must be >= 0, got {b}")
            if kind in ("uniform", "loguniform") and not a <= b:
                raise _err(f"{path}.{kind}", f"expected lo <= hi, got {raw!r}")
            if kind == "loguniform" and a <= 0:
                raise _err(f"{path}.loguniform", f"expected lo > 0, got {a}")
            args: tuple[Any, ...] = (a, b)
        else:
            args = tuple(raw)
        size = table.get("size")
        if size is not None and (
            isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= 64
        ):
            raise _err(f"{path}.size", f"expected an integer in [1, 64], got {size!r}")
        return cls(kind, args, size)

    def draw(self, rng: np.random.Generator) -> Any:
        """One draw (a scalar, or a list of ``size`` draws)."""
        n = 1 if self.size is None else self.size
        if self.kind == "normal":
            z = rng.standard_normal(n)
            vals: list[Any] = [float(self.args[0] + self.args[1] * v) for v in z]
        elif self.kind == "choice":
            u = rng.random(n)
            vals = [self.args[min(int(v * len(self.args)), len(self.args) - 1)] for v in u]
        else:
            u = rng.random(n)
            lo, hi = self.args
            if self.kind == "uniform":
                vals = [float(lo + (hi - lo) * v) for v in u]
            else:
                vals = [
                    float(math.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * v)) for v in u
                ]
        return vals[0] if self.size is None else vals

    @property
    def level(self) -> float:
        """The spread as one number (normal: sigma; uniform: half width; else NaN)."""
        if self.kind == "normal":
            return float(self.args[1])
        if self.kind == "uniform":
            return 0.5 * float(self.args[1] - self.args[0])
        return math.nan

    def plain(self) -> dict[str, Any]:
        """The TOML table form (for hashing and labels)."""
        out: dict[str, Any] = {self.kind: list(self.args)}
        if self.size is not None:
            out["size"] = self.size
        return out

    @property
    def label(self) -> str:
        """Short text: ``uniform(0, 0.05)``, ``±0.01 x4`` (a symmetric uniform)."""
        size = f" x{self.size}" if self.size else ""
        if self.kind == "uniform" and self.args[0] == -self.args[1] != 0:
            return f"\u00b1{self.args[1]:g}{size}"
        args = ", ".join(f"{a:g}" if _is_number(a) else str(a) for a in self.args)
        return f"{self.kind}({args})" + (f" x{self.size}" if self.size else "")


def _row_rng(random_seed: int, key: str, seed: int) -> np.random.Generator:
    # one stream per (spec, key, seed): independent of grid point and scheduling
    return np.random.default_rng([random_seed, zlib.crc32(key.encode()), seed])


@dataclass(frozen=True)
class Row:
    """One run of the sweep.

    Attributes
    ----------
    row_id : str
        Hash of the effective configuration and run settings (16 hex digits).
    seed : int
        The row's seed (given to ``seed_keys`` and to the random draws).
    values : dict
        Swept key -> its grid value for this row (a :class:`Dist` for a random level).
    overrides : dict
        Every dotted override applied to the base configuration (sets, grid values,
        draws, seed keys), concrete.
    config : Config
        The validated configuration of the run.
    mode : {"sim", "hil"}
        How it runs: ``sweep.mode``, or the row's value of a ``"sweep.mode"`` grid axis.
    """

    row_id: str
    seed: int
    values: dict[str, Any]
    overrides: dict[str, Any]
    config: Config = field(repr=False)
    mode: str = "sim"


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested tables -> dotted keys; a distribution table is a leaf."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping) and not any(d in v for d in DIST_KINDS):
            out.update(_flatten(v, key))
        else:
            out[key] = v
    return out


def _value(v: Any, path: str) -> Any:
    """A grid / set / random value: a Dist for a distribution table, else as given."""
    if isinstance(v, Mapping):
        return Dist.parse(v, path)
    return v


def _key(v: Any) -> Any:
    return v.plain() if isinstance(v, Dist) else v


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep spec (see the module docstring)."""

    source: str
    mode: str = "sim"
    duration: float = 30.0
    t_ss: float = 10.0
    seeds: tuple[int, ...] = (0,)
    seed_keys: tuple[str, ...] = ("noise.seed",)
    random_seed: int = 0
    converge_tol: float = 0.05
    base: Config = field(default_factory=Config, repr=False)
    base_file: str | None = None
    sets: dict[str, Any] = field(default_factory=dict)
    blocks: tuple[dict[str, tuple[Any, ...]], ...] = ({},)
    random: dict[str, Dist] = field(default_factory=dict)
    output: Path = Path("hilbridge-out/sweep/sweep.parquet")

    @property
    def format(self) -> str:
        """``"csv"`` for a ``.csv`` output, else ``"parquet"``."""
        return "csv" if self.output.suffix.lower() == ".csv" else "parquet"

    @property
    def swept_keys(self) -> list[str]:
        """Every key a grid block or ``[random]`` varies, in spec order."""
        keys: dict[str, None] = {}
        for block in self.blocks:
            keys.update(dict.fromkeys(block))
        keys.update(dict.fromkeys(self.random))
        return list(keys)

    def settings(self) -> dict[str, Any]:
        """The run settings that are not configuration (part of every row's identity)."""
        return {
            "mode": self.mode,
            "duration": self.duration,
            "t_ss": self.t_ss,
            "converge_tol": self.converge_tol,
        }

    def block_rows(self) -> list[list[Row]]:
        """The rows of each grid block (a row two blocks share appears in both)."""
        return self._block_rows

    @functools.cached_property
    def _block_rows(self) -> list[list[Row]]:
        cache: dict[str, Row] = {}
        out: list[list[Row]] = []
        for b, block in enumerate(self.blocks):
            keys = list(block)
            rows: list[Row] = []
            for combo in itertools.product(*(block[k] for k in keys)):
                values = dict(zip(keys, combo, strict=True))
                for seed in self.seeds:
                    row = self._row(b, values, seed, cache)
                    rows.append(row)
            out.append(rows)
        return out

    def rows(self) -> list[Row]:
        """Every row once (the union of the blocks), in spec order."""
        seen: dict[str, Row] = {}
        for rows in self.block_rows():
            for row in rows:
                seen.setdefault(row.row_id, row)
        return list(seen.values())

    def _row(
        self,
        block: int,
        values: dict[str, Any],
        seed: int,
        cache: dict[str, Row],
    ) -> Row:
        overrides: dict[str, Any] = dict(self.sets)
        for key, v in {**values, **self.random}.items():
            if key in values:
                v = values[key]
            if isinstance(v, Dist):
                v = v.draw(_row_rng(self.random_seed, key, seed))
            if "," in key:  # zipped keys: one value each
                for k, x in zip(_zipped(key), v, strict=True):
                    overrides[k] = x
            else:
                overrides[key] = v
        for key in self.seed_keys:
            overrides[key] = seed
        mode = overrides.pop(MODE_KEY, self.mode)
        if mode not in MODES:
            raise SpecError(MODE_KEY, f"must be one of {MODES}, got {mode!r}", self.source)
        try:
            config = apply_overrides(self.base, **overrides)
        except ConfigError as exc:
            where = "grid" if len(self.blocks) == 1 else f"grid[{block}]"
            shown = ", ".join(f"{k}={json.dumps(_key(v))}" for k, v in values.items())
            raise SpecError(
                exc.field,
                f"{exc.message} (row {where}: {shown or 'no grid keys'}, seed {seed})",
                self.source,
            ) from None
        row_id = row_identity({**self.settings(), "mode": mode}, config)
        row = cache.get(row_id)
        if row is None:
            row = cache[row_id] = Row(row_id, seed, values, overrides, config, mode)
        elif row.values != values:
            row = Row(row_id, seed, values, overrides, config, mode)
        return row


def _zipped(key: str) -> list[str]:
    return [k.strip() for k in key.split(",")]


def _flat(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping):
            out.update(_flat(v, key))
        else:
            out[key] = v
    return out


@functools.cache
def _default_flat() -> dict[str, Any]:
    return _flat(to_mapping(Config()))


def row_identity(settings: Mapping[str, Any], config: Config) -> str:
    """A row's id: a hash of the run settings and of every config value off its default.

    Values at their default are left out, so a field added to the configuration later
    (at its default) keeps every existing id; a run whose configuration differs in any
    value the user set gets another id. (A *changed* default is not seen: delete the
    results to recompute them; each row records its ``hilbridge_version``.)
    """
    defaults = _default_flat()
    flat = _flat(to_mapping(config))
    changed = {k: v for k, v in flat.items() if k not in defaults or defaults[k] != v}
    ident = json.dumps({**settings, "config": changed}, sort_keys=True, default=str)
    return hashlib.sha256(ident.encode()).hexdigest()[:16]


def _seeds(raw: Any) -> tuple[int, ...]:
    if isinstance(raw, bool):
        raise _err("sweep.seeds", f"expected an integer count or an array of seeds, got {raw!r}")
    if isinstance(raw, int):
        if not 1 <= raw <= 1_000_000:
            raise _err("sweep.seeds", f"expected a count in [1, 1000000], got {raw}")
        return tuple(range(raw))
    if isinstance(raw, list) and raw:
        if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in raw):
            raise _err("sweep.seeds", f"expected integers >= 0, got {raw!r}")
        if len(set(raw)) != len(raw):
            raise _err("sweep.seeds", f"repeats a seed: {raw!r}")
        return tuple(raw)
    raise _err("sweep.seeds", f"expected an integer count or a non-empty array, got {raw!r}")


def _number(table: Mapping[str, Any], name: str, default: float, *, positive: bool) -> float:
    v = table.get(name, default)
    if not _is_number(v) or not math.isfinite(v) or (v <= 0 if positive else v < 0):
        bound = "> 0" if positive else ">= 0"
        raise _err(f"sweep.{name}", f"expected a finite number {bound}, got {v!r}")
    return float(v)


def _blocks(raw: Any) -> tuple[dict[str, tuple[Any, ...]], ...]:
    tables = raw if isinstance(raw, list) else [raw]
    blocks: list[dict[str, tuple[Any, ...]]] = []
    for i, table in enumerate(tables):
        where = "grid" if not isinstance(raw, list) else f"grid[{i}]"
        if not isinstance(table, Mapping):
            raise _err(where, f"expected a table of KEY = [values], got {table!r}")
        block: dict[str, tuple[Any, ...]] = {}
        flat = _flatten(table)
        if not flat:
            raise _err(where, "empty grid: give at least one KEY = [values], or leave it out")
        for key, values in flat.items():
            path = f"{where}.{key}"
            if not isinstance(values, list):
                raise _err(path, f"expected an array of values, got {values!r}")
            if not values:
                raise _err(path, "empty list: a grid axis needs at least one value")
            items = tuple(_value(v, f"{path}[{j}]") for j, v in enumerate(values))
            if "," in key:
                n = len(_zipped(key))
                for j, v in enumerate(items):
                    if not isinstance(v, list) or len(v) != n:
                        raise _err(f"{path}[{j}]", f"expected an array of {n} values, got {v!r}")
            canon = [json.dumps(_key(v), sort_keys=True) for v in items]
            if len(set(canon)) != len(canon):
                raise _err(path, f"repeats a value: {values!r}")
            block[key] = items
        blocks.append(block)
    return tuple(blocks)


def parse_spec(table: Mapping[str, Any], source: str, base_dir: Path | None = None) -> SweepSpec:
    """Build a :class:`SweepSpec` from a TOML table (see the module docstring).

    Raises
    ------
    SpecError
        Unknown section or key, a bad value, an empty grid, a base configuration that
        cannot be loaded, or a row whose configuration fails validation (the dotted field
        is named). Every row is built and validated here, before anything runs.
    """
    try:
        return _parse(table, source, base_dir or Path("."))
    except SpecError as exc:
        if exc.source:
            raise
        raise SpecError(exc.field, exc.message, source) from None


def _parse(table: Mapping[str, Any], source: str, base_dir: Path) -> SweepSpec:
    for key in table:
        if key not in _TOP_KEYS:
            raise _err(str(key), f"unknown section; known: {', '.join(_TOP_KEYS)}")
    sweep = table.get("sweep", {})
    if not isinstance(sweep, Mapping):
        raise _err("sweep", f"expected a table, got {sweep!r}")
    for key in sweep:
        if key not in _SWEEP_KEYS:
            raise _err(f"sweep.{key}", f"unknown key; known: {', '.join(_SWEEP_KEYS)}")
    mode = sweep.get("mode", "sim")
    if mode not in MODES:
        raise _err("sweep.mode", f"must be one of {MODES}, got {mode!r}")
    duration = _number(sweep, "duration", 30.0, positive=True)
    if duration > 3600:
        raise _err("sweep.duration", f"must be <= 3600 s, got {duration}")
    t_ss = _number(sweep, "t_ss", 10.0, positive=False)
    converge_tol = _number(sweep, "converge_tol", 0.05, positive=True)
    seeds = _seeds(sweep.get("seeds", 1))
    seed_keys_raw = sweep.get("seed_keys", ["noise.seed"])
    if not isinstance(seed_keys_raw, list) or not all(isinstance(k, str) for k in seed_keys_raw):
        raise _err("sweep.seed_keys", f"expected an array of dotted keys, got {seed_keys_raw!r}")
    random_seed = sweep.get("random_seed", 0)
    if isinstance(random_seed, bool) or not isinstance(random_seed, int) or random_seed < 0:
        raise _err("sweep.random_seed", f"expected an integer >= 0, got {random_seed!r}")
    base_file = sweep.get("config")
    if base_file is not None and not isinstance(base_file, str):
        raise _err("sweep.config", f"expected a path string, got {base_file!r}")
    if base_file is not None:
        path = Path(base_file) if os.path.isabs(base_file) else base_dir / base_file
        try:
            base = load_config(path)
        except ConfigError as exc:
            raise SpecError("sweep.config", str(exc)) from None
        base_file = str(path)
    else:
        base = Config()
    stem = Path(source).stem or "sweep"
    output_raw = sweep.get("output", f"hilbridge-out/sweep/{stem}.parquet")
    if not isinstance(output_raw, str) or not output_raw.strip():
        raise _err("sweep.output", f"expected a path string, got {output_raw!r}")
    output = Path(output_raw)
    if output.suffix.lower() not in (".parquet", ".csv"):
        raise _err("sweep.output", f"must end in .parquet or .csv, got {output_raw!r}")

    sets_raw = table.get("set", {})
    if not isinstance(sets_raw, Mapping):
        raise _err("set", f"expected a table, got {sets_raw!r}")
    sets = _flatten(sets_raw)
    for key, v in sets.items():
        if isinstance(v, Mapping):
            raise _err(f"set.{key}", "a distribution belongs in [random] or [grid]")
    blocks = _blocks(table["grid"]) if "grid" in table else ({},)
    random_raw = table.get("random", {})
    if not isinstance(random_raw, Mapping):
        raise _err("random", f"expected a table, got {random_raw!r}")
    random: dict[str, Dist] = {}
    for key, v in _flatten(random_raw).items():
        if not isinstance(v, Mapping):
            raise _err(f"random.{key}", f"expected a distribution table, got {v!r}")
        random[key] = Dist.parse(v, f"random.{key}")
    swept = [k for b in blocks for k in b] + list(random)
    for key in swept:
        if key in seed_keys_raw:
            raise _err(key, "is a seed key (sweep.seed_keys): the seeds set it")
    for key in random:
        if any(key in b for b in blocks):
            raise _err(f"random.{key}", "is also a grid key")
    spec = SweepSpec(
        source=source,
        mode=mode,
        duration=duration,
        t_ss=t_ss,
        seeds=seeds,
        seed_keys=tuple(seed_keys_raw),
        random_seed=random_seed,
        converge_tol=converge_tol,
        base=base,
        base_file=base_file,
        sets=sets,
        blocks=blocks,
        random=random,
        output=output,
    )
    spec.block_rows()  # builds and validates every row: errors before any run
    return spec


def load_spec(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and validate a sweep spec file (every row is validated; nothing runs)."""
    source = os.fspath(path)
    try:
        text = Path(source).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError("", "no such file", source) from None
    except IsADirectoryError:
        raise SpecError("", "is a directory, not a TOML file", source) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError("", f"cannot read: {exc}", source) from None
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError("", f"TOML syntax error: {exc}", source) from None
    return parse_spec(table, source, Path(source).parent)
