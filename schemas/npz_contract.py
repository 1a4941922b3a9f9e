"""Contracts for NPZ files: every key with its shape, dtype, units and frame.

A :class:`Field` documents one key; an :class:`NpzContract` checks a file
(loaded with ``allow_pickle=False``) and returns every violation as a
:class:`~core.errors.SchemaError` naming the file, the key, the frame where
it applies, what was expected and what was found.

Shapes mix integers and symbols: ``("T", 22, 3)``. A symbol is bound by the
first key that uses it and must agree in every other key; a contract can
restrict a symbol to a set of values (``{"P": (66, 72, 156)}``). Keys may
hold a ``{name}`` placeholder (``joints/{seq}``) to describe a family.
"""

from __future__ import annotations

import re
import zipfile
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.errors import SchemaError

DTYPES = ("float", "int", "bool", "str")
EXTRA_PREFIX = "extra/"
"""Keys under this prefix are free for tools to add; contracts ignore them."""


@dataclass(frozen=True)
class Field:
    """One NPZ key.

    key : name, possibly with one ``{placeholder}``
    shape : dims, ints or symbols (``"T"``: frames); ``()`` for a scalar
    dtype : ``float`` | ``int`` | ``bool`` | ``str``
    doc : what it holds; units : e.g. ``m``, ``rad``, ``N``; frame : coordinate frame
    required : whether the key must be present
    finite : floats must be finite (NaN allowed only where ``nan_unless`` is False)
    value_range : inclusive (low, high) bounds for numbers
    choices : allowed values for strings
    nan_unless : name of a bool key of shape (T, ...) that marks where values are required
    alt_shapes : other accepted shapes (e.g. without a leading samples axis)
    """

    key: str
    shape: tuple[int | str, ...]
    dtype: str
    doc: str
    units: str = ""
    frame: str = ""
    required: bool = True
    finite: bool = True
    value_range: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None
    nan_unless: str | None = None
    alt_shapes: tuple[tuple[int | str, ...], ...] = ()

    def describe(self) -> str:
        dims = " or ".join(_shape_text(s) for s in (self.shape, *self.alt_shapes))
        extra = ", ".join(x for x in (self.units, self.frame) if x)
        return f"{self.key}: {dims} {self.dtype}" + (f", {extra}" if extra else "")

    def pattern(self) -> re.Pattern[str] | None:
        if "{" not in self.key:
            return None
        return re.compile("^" + re.sub(r"\\\{\w+\\\}", r"(.+)", re.escape(self.key)) + "$")


@dataclass(frozen=True)
class ArrayHeader:
    """What a ``.npy`` member's header says: its shape and dtype (nothing decompressed)."""

    shape: tuple[int, ...]
    dtype: np.dtype

    @property
    def ndim(self) -> int:
        return len(self.shape)


def _arr(v):
    return v if isinstance(v, ArrayHeader) else np.asarray(v)


def _kind_ok(arr: np.ndarray, dtype: str) -> bool:
    k = arr.dtype.kind
    return {"float": k == "f", "int": k in "iu", "bool": k == "b", "str": k == "U"}[dtype]


def _shape_text(shape: tuple) -> str:
    return "(" + ", ".join(str(d) for d in shape) + ("," if len(shape) == 1 else "") + ")"


CrossCheck = Callable[[Mapping[str, np.ndarray], str], list[SchemaError]]


@dataclass
class NpzContract:
    """A versioned NPZ layout: fields, allowed symbol values and cross-key checks."""

    name: str
    version: str
    fields: list[Field]
    symbols: dict[str, tuple[int, ...]] = field(default_factory=dict)
    checks: list[CrossCheck] = field(default_factory=list)
    free_prefixes: tuple[str, ...] = ()
    """Key prefixes (besides ``extra/``) whose keys the contract does not check."""

    def field(self, key: str) -> Field:
        return next(f for f in self.fields if f.key == key)

    def field_for(self, key: str) -> Field | None:
        """The field that describes ``key`` (a plain key or a member of a family)."""
        for f in self.fields:
            if f.key == key if f.pattern() is None else f.pattern().match(key):
                return f
        return None

    def check_values(self, path: str | Path, headers: Mapping[str, ArrayHeader],
                     keep: Callable[[str], bool] = lambda key: False
                     ) -> tuple[dict[str, np.ndarray], list[SchemaError]]:
        """Load the members of an archive whose headers passed :meth:`validate_headers`
        one at a time and check their values (choices, finiteness, ranges), holding only
        one array in memory; returns the arrays ``keep(key)`` asks for and the problems.
        A key whose field has ``nan_unless`` is checked without its mask."""
        path = Path(path)
        kept: dict[str, np.ndarray] = {}
        errors: list[SchemaError] = []
        try:
            with zipfile.ZipFile(path) as zf:
                for key in headers:
                    with zf.open(key + ".npy") as fh:
                        arr = np.lib.format.read_array(fh, allow_pickle=False)
                    f = self.field_for(key)
                    if f is not None:
                        errors += self._check_values(f, key, arr, {}, str(path))
                    if keep(key):
                        kept[key] = arr
                    del arr
        except ZIP_ERRORS as exc:
            errors.append(SchemaError(path, None, "an NPZ (zip of .npy) archive",
                                      f"unreadable data ({_zip_reason(exc)})"))
        return kept, errors

    # -------------------------------------------------------------- reading
    def load(self, path: str | Path, max_unpacked_bytes: int | None = None
             ) -> tuple[dict[str, np.ndarray], list[SchemaError]]:
        """Read every array of ``path`` without pickle; unreadable keys become errors.

        max_unpacked_bytes : when given, the archive is first inspected with
            :func:`inspect_archive` and nothing is decompressed if it fails
        """
        path = Path(path)
        errors: list[SchemaError] = []
        data: dict[str, np.ndarray] = {}
        if max_unpacked_bytes is not None:
            errors = inspect_archive(path, max_unpacked_bytes)
            if errors:
                return data, errors
        try:
            with np.load(path, allow_pickle=False) as z:
                for key in z.files:
                    try:
                        data[key] = z[key]
                    except ValueError as exc:
                        if "pickle" not in str(exc).lower():
                            raise
                        errors.append(SchemaError(path, key, "a numeric or string array "
                                                  "(no pickle)", "a pickled object array"))
        except FileNotFoundError:
            errors.append(SchemaError(path, None, "an existing .npz file", "no such file"))
        except ZIP_ERRORS as exc:
            errors.append(SchemaError(path, None, "an NPZ (zip of .npy) archive",
                                      f"unreadable data ({_zip_reason(exc)})"))
        return data, errors

    def validate_file(self, path: str | Path) -> list[SchemaError]:
        data, errors = self.load(path)
        if errors and not data:
            return errors
        return errors + self.validate(data, str(path))

    # ----------------------------------------------------------- validation
    def validate(self, data: Mapping[str, np.ndarray], file: str | None = None,
                 headers_only: bool = False) -> list[SchemaError]:
        """All violations of the contract by ``data`` (an empty list when valid).

        headers_only : ``data`` holds :class:`ArrayHeader` values; only keys, dtypes and
            shapes are checked (see :meth:`validate_headers`)
        """
        errors: list[SchemaError] = []
        version = data.get("schema_version")
        if (version is not None and not isinstance(version, ArrayHeader)
                and str(np.asarray(version)) != self.version):
            errors.append(SchemaError(file, "schema_version", f"'{self.version}'",
                                      f"'{np.asarray(version)}'"))
        plain = [f for f in self.fields if f.pattern() is None]
        families = [f for f in self.fields if f.pattern() is not None]
        bound: dict[str, int] = {}
        for f in plain:
            if f.key not in data:
                if f.required:
                    errors.append(SchemaError(file, f.key, f.describe(), "the key is missing"))
                continue
            errors += self._check(f, f.key, _arr(data[f.key]), data, bound, file)
        known = {f.key for f in plain}
        groups: dict[str, dict[str, int]] = {}
        for key in data:
            if key in known:
                continue
            for f in families:
                m = f.pattern().match(key)
                if m:
                    local = groups.setdefault(m.group(1), dict(bound))
                    errors += self._check(f, key, _arr(data[key]), data, local, file)
                    break
            else:
                if not key.startswith((EXTRA_PREFIX, *self.free_prefixes)):
                    errors.append(SchemaError(file, key, "one of the contract's keys ("
                                              + ", ".join(f.key for f in self.fields)
                                              + f") or a key under '{EXTRA_PREFIX}'",
                                              "an unknown key"))
        for f in families:
            if f.required:
                for name in groups:
                    key = f.key.replace(f.key[f.key.index("{"):f.key.index("}") + 1], name)
                    if key not in data:
                        errors.append(SchemaError(file, key, f.describe(), "the key is missing"))
        if not errors and not headers_only:
            for check in self.checks:
                errors += check(data, file)
        return errors

    def validate_headers(self, headers: Mapping[str, ArrayHeader], file: str | None = None
                         ) -> list[SchemaError]:
        """The violations that the members' headers alone show (keys, dtypes, shapes and
        the symbols they bind), from :func:`read_headers`: nothing is decompressed."""
        return self.validate(headers, file, headers_only=True)

    def _check(self, f: Field, key: str, arr: np.ndarray, data: Mapping[str, np.ndarray],
               bound: dict[str, int], file: str | None) -> list[SchemaError]:
        if not _kind_ok(arr, f.dtype):
            return [SchemaError(file, key, f"dtype {f.dtype} ({f.describe()})",
                                f"dtype {arr.dtype}")]
        shape_err = self._check_shape(f, key, arr.shape, bound, file)
        if shape_err is not None and f.alt_shapes:
            if any(self._check_shape(f, key, arr.shape, bound, file, alt) is None
                   for alt in f.alt_shapes):
                shape_err = None
            else:
                specs = " or ".join(_shape_text(sp) for sp in (f.shape, *f.alt_shapes))
                shape_err = SchemaError(file, key, f"shape {specs} (consistent with the keys "
                                        "before it)", f"shape {_shape_text(arr.shape)}")
        if shape_err:
            return [shape_err]
        if isinstance(arr, ArrayHeader):
            return []
        return self._check_values(f, key, arr, data, file)

    def _check_values(self, f: Field, key: str, arr: np.ndarray,
                      data: Mapping[str, np.ndarray], file: str | None) -> list[SchemaError]:
        """The value checks of one array whose dtype and shape passed: choices,
        finiteness, range."""
        if f.dtype == "str" and f.choices is not None:
            values = np.unique(arr)
            bad = [str(v) for v in values if str(v) not in f.choices]
            if bad:
                return [SchemaError(file, key, f"one of {list(f.choices)}", repr(bad[0]))]
        if f.dtype == "float" and f.finite:
            ok = np.isfinite(arr)
            if f.nan_unless is not None and f.nan_unless in data:
                mask = np.asarray(data[f.nan_unless]).astype(bool)
                if mask.shape == arr.shape[: mask.ndim]:
                    ok = ok | ~mask.reshape(mask.shape + (1,) * (arr.ndim - mask.ndim))
            if not ok.all():
                return [self._frame_error(f, key, ~ok, "finite values", "NaN or inf", file)]
        if f.value_range is not None and f.dtype in ("float", "int") and arr.size:
            lo, hi = f.value_range
            bad = np.isfinite(arr) & ((arr < lo) | (arr > hi)) if f.dtype == "float" else (
                (arr < lo) | (arr > hi))
            if bad.any():
                first = arr[bad].flat[0]
                return [self._frame_error(f, key, bad, f"values in [{lo}, {hi}]",
                                          f"{first!r}", file)]
        return []

    def _check_shape(self, f: Field, key: str, shape: tuple[int, ...], bound: dict[str, int],
                     file: str | None, spec: tuple | None = None) -> SchemaError | None:
        spec = f.shape if spec is None else spec
        want = _shape_text(spec)
        if len(shape) != len(spec):
            return SchemaError(file, key, f"shape {want}", f"shape {_shape_text(shape)}")
        trial = dict(bound)
        for dim, size in zip(spec, shape, strict=True):
            if isinstance(dim, int):
                if dim != size:
                    return SchemaError(file, key, f"shape {want}", f"shape {_shape_text(shape)}")
                continue
            allowed = self.symbols.get(dim)
            if allowed is not None and size not in allowed:
                return SchemaError(file, key, f"shape {want} with {dim} in {list(allowed)}",
                                   f"shape {_shape_text(shape)}")
            if dim in trial and trial[dim] != size:
                return SchemaError(file, key, f"shape {want} with {dim} = {trial[dim]} "
                                   "(as in the keys before it)", f"shape {_shape_text(shape)}")
            trial.setdefault(dim, size)
        bound.update(trial)
        return None

    @staticmethod
    def _frame_error(f: Field, key: str, bad: np.ndarray, expected: str, actual: str,
                     file: str | None) -> SchemaError:
        frame = None
        if f.shape and f.shape[0] == "T" and bad.ndim >= 1:
            frame = int(np.argwhere(bad)[0][0])
        return SchemaError(file, key, expected, actual, frame=frame)

    def describe(self) -> str:
        """Markdown table of the contract (for docs and ``--help``)."""
        rows = [f"### {self.name} (`{self.version}`)", "",
                "| key | shape | dtype | units | frame | required | meaning |",
                "|---|---|---|---|---|---|---|"]
        for f in self.fields:
            rows.append(f"| `{f.key}` | {_shape_text(f.shape)} | {f.dtype} | {f.units} | "
                        f"{f.frame} | {'yes' if f.required else 'no'} | {f.doc} |")
        return "\n".join(rows)


MAX_MEMBERS = 100_000
ZIP_ERRORS = (zipfile.BadZipFile, OSError, ValueError, EOFError, SyntaxError,
              NotImplementedError, RuntimeError, zlib.error, KeyError, OverflowError)
"""What reading a hostile zip can raise: a corrupt deflate stream (``zlib.error``), an
unsupported method such as deflate64 (``NotImplementedError``), an encrypted member
(``RuntimeError``), a CRC mismatch or truncation (``BadZipFile``, ``EOFError``), a
malformed ``.npy`` header (``ValueError``, ``SyntaxError``)."""
COMPRESSIONS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflate"}


def _zip_reason(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    if isinstance(exc, zlib.error):
        return f"a corrupt deflate stream ({text})"
    return text[:200]


def read_headers(path: str | Path, max_unpacked_bytes: int
                 ) -> tuple[dict[str, ArrayHeader], list[SchemaError]]:
    """Every member's :class:`ArrayHeader`, read from the zip directory and the ``.npy``
    headers alone, before any array is decompressed, with the problems found: members
    that are not ``.npy``, repeated names, encrypted members or compression other than
    stored / deflate, object (pickle) arrays, headers whose shape disagrees with the
    member's declared size, and a total decompressed size above ``max_unpacked_bytes``
    (a compressed bomb). Reading a member later yields at most its declared size (zip
    readers stop there and check the CRC), so the headers bound what loading costs."""
    path = Path(path)
    errors: list[SchemaError] = []
    headers: dict[str, ArrayHeader] = {}
    total = 0
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
            if len(infos) > MAX_MEMBERS:
                return {}, [SchemaError(path, None, f"at most {MAX_MEMBERS} arrays",
                                        f"{len(infos)} zip members")]
            for info in infos:
                key = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
                if not info.filename.endswith(".npy") or info.is_dir():
                    errors.append(SchemaError(path, info.filename, "only .npy members",
                                              "another kind of zip member"))
                    continue
                if key in headers:
                    errors.append(SchemaError(path, key, "each array once",
                                              "a repeated zip member name"))
                    continue
                if info.flag_bits & 0x1:
                    errors.append(SchemaError(path, key, "an unencrypted member",
                                              "an encrypted member"))
                    continue
                if info.compress_type not in COMPRESSIONS:
                    errors.append(SchemaError(path, key, "stored or deflate compression",
                                              f"zip compression method {info.compress_type}"))
                    continue
                total += info.file_size
                if total > max_unpacked_bytes:
                    return headers, errors + [SchemaError(
                        path, key, f"at most {max_unpacked_bytes / 2**20:.0f} MiB of arrays "
                        "once decompressed", f"more than that (declared {total / 2**20:.0f}"
                        " MiB so far; a compressed bomb?)")]
                with zf.open(info) as f:
                    version = np.lib.format.read_magic(f)
                    read = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                            else np.lib.format.read_array_header_2_0)
                    shape, _, dtype = read(f, max_header_size=10_000)
                    header = f.tell()
                if dtype.hasobject:
                    errors.append(SchemaError(path, key, "a numeric or string array "
                                              "(no pickle)", "a pickled object array"))
                    continue
                nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
                if nbytes != info.file_size - header:
                    errors.append(SchemaError(path, key, f"{nbytes} bytes of data for shape "
                                              f"{shape} {dtype}",
                                              f"{info.file_size - header} bytes"))
                    continue
                headers[key] = ArrayHeader(tuple(int(d) for d in shape), dtype)
    except FileNotFoundError:
        return {}, [SchemaError(path, None, "an existing .npz file", "no such file")]
    except ZIP_ERRORS as exc:
        return {}, [SchemaError(path, None, "an NPZ (zip of .npy) archive",
                                f"unreadable data ({_zip_reason(exc)})")]
    return headers, errors


def inspect_archive(path: str | Path, max_unpacked_bytes: int) -> list[SchemaError]:
    """The problems :func:`read_headers` finds (nothing is decompressed)."""
    return read_headers(path, max_unpacked_bytes)[1]
