"""The generated C codec of ``savgs.dbc`` for Python, through cffi (API mode) (DESIGN.md §5).

One job: build and load the compiled frame codec (``dbc.csource``'s sources: cantools'
pack/unpack, the E2E profile 2 CRC, the frame-level encode/decode) and offer it with
``dbc.codec.Codec``'s interface for payloads: ``decode_data(frame_id, data) -> Decoded``,
``encode_data(name, signals, counter) -> bytes`` and ``profile2_crc``. Results equal the
Python codec's (tests hold them equal on random values); everything the C does not
decide — the wording of an error, an unknown frame, a wrong DLC, a bad counter or value —
is handed to the Python codec, so errors read the same on both paths.

The extension (``_savgs_codec``) is built by the install step (``make venv``:
``python -m dbc.ccodec build``) next to this module and carries the sha256 of the sources
it was compiled from; loading one that is missing or built from another DBC or generator
raises ``DbcError`` naming the file and the command that rebuilds it.

    python -m dbc.ccodec build [--dir DIR]
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.machinery
import importlib.util
import shutil
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType

import can

from common.atomic import write_files
from common.ccompiler import BuildError, check_python_headers, find_compiler
from dbc import csource
from dbc.codec import DEFAULT_DBC_PATH, Codec, DbcError, Decoded, SignalValues, load_codec

DEFAULT_EXTENSION_DIR = Path(__file__).resolve().parent
MODULE_NAME = "_savgs_codec"
# Same standard and optimisation as the flashed build; the strict warning flags are applied
# to the same sources by firmware_model.cbuild (cffi's wrapper code is not -pedantic clean).
EXT_FLAGS = ("-std=c99", "-O2")
REBUILD = "python -m dbc.ccodec build (make venv does it)"

_CDEF = """
int savgs_codec_signal_count(uint32_t frame_id);
int savgs_codec_decode(uint32_t frame_id, const uint8_t *data, size_t length, double *signals,
                       int *counter, int *crc_ok, uint32_t *out_of_range);
int savgs_codec_encode(uint32_t frame_id, const double *signals, int counter, uint8_t *data, size_t size,
                       int *bad_signal);
uint8_t savgs_e2e_profile2_crc(const uint8_t *data, size_t length, uint8_t data_id);
const char *savgs_codec_ext_source_sha256(void);
#define SAVGS_CODEC_MAX_SIGNALS ...
"""


def _sources_sha256(files: Mapping[str, str]) -> str:
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(name.encode() + b"\0" + files[name].encode() + b"\0")
    h.update(f"{' '.join(EXT_FLAGS)}:{_CDEF}".encode())
    return h.hexdigest()


def source_sha256(dbc_path: str | Path = DEFAULT_DBC_PATH) -> str:
    """Hash of the sources an extension for this DBC is compiled from."""
    return _sources_sha256(csource.generate(dbc_path))


def build_extension(dbc_path: str | Path = DEFAULT_DBC_PATH, out_dir: str | Path = DEFAULT_EXTENSION_DIR) -> Path:
    """Generate the C for ``dbc_path`` and compile it into ``out_dir``; returns the path.
    ``DbcError`` if there is no compiler, no Python headers, or the compile fails."""
    import cffi  # build-time only

    try:
        find_compiler()
        check_python_headers()
    except BuildError as exc:
        raise DbcError(str(exc)) from None
    files = csource.generate(dbc_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{MODULE_NAME}.", dir=out) as tmp:
        src_dir = Path(tmp) / "src"
        write_files(src_dir, files)
        ffi = cffi.FFI()
        ffi.cdef(_CDEF)
        preamble = (f'#include "{csource.CODEC_HEADER}"\n#include "{csource.E2E_HEADER}"\n'
                    "static const char *savgs_codec_ext_source_sha256(void) "
                    f'{{ return "{_sources_sha256(files)}"; }}\n')
        sources = [str(src_dir / n) for n in (csource.DBC_SOURCE, csource.E2E_SOURCE, csource.CODEC_SOURCE)]
        ffi.set_source(MODULE_NAME, preamble, sources=sources, include_dirs=[str(src_dir)],
                       extra_compile_args=[*EXT_FLAGS], libraries=["m"])
        try:
            built = Path(ffi.compile(tmpdir=tmp))
        except Exception as exc:   # setuptools' CompileError/LinkError and friends
            raise DbcError(f"{dbc_path}: cffi build of the C codec failed: {exc}") from None
        target = out / built.name
        shutil.move(str(built), target)   # same directory: an atomic rename
    return target


def load_extension(dbc_path: str | Path = DEFAULT_DBC_PATH, ext_dir: str | Path = DEFAULT_EXTENSION_DIR
                   ) -> ModuleType:
    """The compiled codec; ``DbcError`` naming the file if it is missing or stale for ``dbc_path``."""
    path = Path(ext_dir) / (MODULE_NAME + importlib.machinery.EXTENSION_SUFFIXES[0])
    if not path.is_file():
        raise DbcError(f"{path}: C codec extension not built; build it: {REBUILD}")
    spec = importlib.util.spec_from_file_location(MODULE_NAME, path)
    if spec is None or spec.loader is None:
        raise DbcError(f"{path}: cannot load the C codec extension")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    built_from = module.ffi.string(module.lib.savgs_codec_ext_source_sha256()).decode()
    expected = source_sha256(dbc_path)
    if built_from != expected:
        raise DbcError(f"{path}: stale C codec extension: built from sources {built_from[:12]}…, the sources "
                       f"for {dbc_path} are now {expected[:12]}…; rebuild: {REBUILD}")
    return module


class CCodec:
    """``Codec``'s payload interface on the compiled codec (module docstring)."""

    def __init__(self, codec: Codec, extension: ModuleType) -> None:
        self._codec = codec
        ffi, lib = extension.ffi, extension.lib
        self._ffi, self._lib = ffi, lib
        self._decode, self._encode, self._crc = lib.savgs_codec_decode, lib.savgs_codec_encode, \
            lib.savgs_e2e_profile2_crc
        self._signals = ffi.new("double[]", lib.SAVGS_CODEC_MAX_SIGNALS)
        self._counter, self._crc_ok = ffi.new("int *"), ffi.new("int *")
        self._mask, self._bad = ffi.new("uint32_t *"), ffi.new("int *")
        self._out = ffi.new("uint8_t[]", max(spec.dlc for spec in codec.frames.values()))
        self._by_id = {spec.frame_id: (name, spec.signal_names) for name, spec in codec.frames.items()}
        self._by_name = {name: (spec.frame_id, spec.signal_names, frozenset(spec.signal_names))
                         for name, spec in codec.frames.items()}
        for spec in codec.frames.values():
            if lib.savgs_codec_signal_count(spec.frame_id) != len(spec.signal_names):
                raise DbcError(f"{codec.source}: the C codec was built from another DBC (frame {spec.name})")

    @property
    def codec(self) -> Codec:
        """The Python codec this one mirrors."""
        return self._codec

    def profile2_crc(self, payload: bytes, data_id: int) -> int:
        """E2E profile 2 CRC of a payload (byte 0 not covered), as ``dbc.e2e.profile2_crc``."""
        return self._crc(payload, len(payload), data_id)

    def decode_data(self, frame_id: int, data: bytes) -> Decoded:
        """Decode a raw payload of standard frame ``frame_id``, as ``Codec.decode_data``."""
        entry = self._by_id.get(frame_id)
        if type(data) is not bytes:
            data = bytes(data)
        if entry is None or self._decode(frame_id, data, len(data), self._signals, self._counter, self._crc_ok,
                                         self._mask) != 0:
            return self._codec.decode_data(frame_id, data)   # unknown ID or wrong DLC: the Python wording
        name, names = entry
        values = self._ffi.unpack(self._signals, len(names))
        mask = self._mask[0]
        bad = tuple(n for k, n in enumerate(names) if mask >> k & 1) if mask else ()
        # strict=False: the C wrote exactly len(names) values, and the check costs ~0.3 µs a frame
        return Decoded(name, dict(zip(names, values, strict=False)), self._counter[0], bool(self._crc_ok[0]),
                       None, bad)

    def decode_signals(self, frame_id: int, data: bytes) -> tuple[list[float], int, bool, int] | None:
        """The allocation-light decode for a hot loop: (payload signal values in DBC order
        — ``Codec.frames[name].signal_names`` —, alive counter, CRC ok, bit k set if signal k
        is out of range), or None for an unknown ID or a wrong DLC (``decode_data`` says why).
        The values are as ``decode_data``'s; only the packaging differs."""
        entry = self._by_id.get(frame_id)
        if entry is None or self._decode(frame_id, data, len(data), self._signals, self._counter, self._crc_ok,
                                         self._mask) != 0:
            return None
        return self._ffi.unpack(self._signals, len(entry[1])), self._counter[0], bool(self._crc_ok[0]), self._mask[0]

    def encode_data(self, name: str, signals: SignalValues, counter: int) -> bytes:
        """Payload of frame ``name`` with the E2E CRC applied, as ``Codec.encode_data``
        (``EncodeError`` from the Python codec for anything the C refuses)."""
        entry = self._by_name.get(name)
        if entry is not None and signals.keys() == entry[2] and type(counter) is int:
            frame_id, names, _ = entry
            try:
                values = [float(signals[n]) for n in names]
            except (TypeError, ValueError):
                values = None
            if values is not None:
                n = self._encode(frame_id, values, counter, self._out, len(self._out), self._bad)
                if n > 0:
                    return self._ffi.unpack(self._ffi.cast("char *", self._out), n)
        return self._codec.encode_data(name, signals, counter)   # raises the Python codec's EncodeError


class CWireCodec(Codec):
    """``dbc.codec.Codec`` whose frame ``decode`` and ``encode`` run on the compiled codec: the
    drop-in the daemon's cycle takes when ``firmware: c`` (``daemon.firmware``). Every other
    method, and every frame the C does not take as it is (error, remote, extended or FD
    mismatch, wrong DLC, unknown ID, a value or counter the C refuses), is the Python codec's,
    so results and error wording are the same on both paths (tests hold them equal)."""

    def __init__(self, codec: Codec, extension: ModuleType) -> None:
        self.__dict__.update(codec.__dict__)   # the same frames and database, not parsed again
        self._c = CCodec(codec, extension)
        self._c_encode = self._c.encode_data
        ffi, lib = extension.ffi, extension.lib
        self._c_decode, self._unpack = lib.savgs_codec_decode, ffi.unpack
        self._signals = ffi.new("double[]", lib.SAVGS_CODEC_MAX_SIGNALS)
        self._counter, self._crc_ok, self._mask = ffi.new("int *"), ffi.new("int *"), ffi.new("uint32_t *")
        # frame ID -> (name, payload signal names, their count, DLC, FD): the checks Codec.decode makes first
        self._wire = {spec.frame_id: (name, spec.signal_names, len(spec.signal_names), spec.dlc, spec.fd)
                      for name, spec in codec.frames.items()}
        self._msg_args = {name: (spec.frame_id, spec.fd, spec.brs) for name, spec in codec.frames.items()}

    def decode(self, msg: can.Message) -> Decoded:
        """``Codec.decode`` with the C unpacking, CRC and range check."""
        frame_id = msg.arbitration_id
        entry = self._wire.get(frame_id)
        if (entry is None or msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame
                or msg.is_fd != entry[4]):
            return Codec.decode(self, msg)
        name, names, n, dlc, _ = entry
        data = msg.data
        if msg.dlc != dlc or len(data) != dlc:
            return Codec.decode(self, msg)
        if type(data) is not bytes:
            data = bytes(data)
        if self._c_decode(frame_id, data, dlc, self._signals, self._counter, self._crc_ok, self._mask) != 0:
            return Codec.decode(self, msg)
        mask = self._mask[0]
        bad = tuple(s for k, s in enumerate(names) if mask >> k & 1) if mask else ()
        # strict=False: the C wrote exactly n values
        return Decoded(name, dict(zip(names, self._unpack(self._signals, n), strict=False)), self._counter[0],
                       bool(self._crc_ok[0]), None, bad)

    def encode(self, name: str, signals: SignalValues, counter: int, timestamp_s: float = 0.0) -> can.Message:
        """``Codec.encode`` with the C packing and CRC (``EncodeError`` as the Python codec's)."""
        args = self._msg_args.get(name)
        if args is None:
            return Codec.encode(self, name, signals, counter, timestamp_s)
        frame_id, fd, brs = args
        return can.Message(timestamp=timestamp_s, arbitration_id=frame_id, is_extended_id=False, is_fd=fd,
                           bitrate_switch=brs, data=self._c_encode(name, signals, counter))


def load_c_wire_codec(codec: Codec, ext_dir: str | Path = DEFAULT_EXTENSION_DIR) -> CWireCodec:
    """``codec`` with its frames encoded and decoded in C (``DbcError`` if the build for
    ``codec.source`` is missing or stale)."""
    return CWireCodec(codec, load_extension(codec.source, ext_dir))


def load_c_codec(dbc_path: str | Path = DEFAULT_DBC_PATH, ext_dir: str | Path = DEFAULT_EXTENSION_DIR) -> CCodec:
    """The compiled codec for ``dbc_path`` (``DbcError`` if the DBC is bad or the build missing/stale)."""
    return CCodec(load_codec(dbc_path), load_extension(dbc_path, ext_dir))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dbc.ccodec", description=__doc__.splitlines()[0])
    ap.add_argument("command", choices=["build"])
    ap.add_argument("--dbc", default=str(DEFAULT_DBC_PATH))
    ap.add_argument("--dir", default=str(DEFAULT_EXTENSION_DIR), help="where the extension goes")
    args = ap.parse_args(argv)
    try:
        print(f"built {build_extension(args.dbc, args.dir)}")
    except DbcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
