"""Build the generated firmware sources (controller and DBC codec) into a C99 library and
the CSV harness, refusing sources that are stale against their inputs (DESIGN.md §5,
"generated, not hand-written").

One job: compile a directory of generated C with the project's strict flags. Before
anything is compiled, every ``savgs-input: PATH sha256=HEX`` stamp in every ``.c``/``.h``
of the directory is checked against the file it names (relative to the working
directory): a changed or missing input refuses the build with one line naming the
generated file and the input. Then every ``.c`` but the harness goes into
``libsavgs_firmware.a`` and the harness (``savgs_fw_harness.c``) is linked against it.

    python -m firmware_model.cbuild out/firmware [--cc gcc]

Exit 2 with one line on a stale source, a missing compiler or a compile error.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from common.ccompiler import BuildError, find_compiler
from common.config import ConfigError, file_sha256
from common.paths import resolve_portable

# The warning contract: strict C99, every warning an error.
C_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2")
LINK_LIBS = ("-lm",)
LIBRARY = "libsavgs_firmware.a"
HARNESS = "savgs_fw_harness"
HARNESS_SOURCE = "savgs_fw_harness.c"
STAMP_RE = re.compile(r"savgs-input: (?P<path>\S+) sha256=(?P<sha>[0-9a-f]{64})")
EXIT_BAD_INPUT = 2


def check_stamps(source_dir: str | Path) -> int:
    """Check every input stamp of the generated sources in ``source_dir``; returns how many
    were checked. ``ConfigError(generated file, input, ...)`` on the first stale one."""
    checked = 0
    for src in sorted(Path(source_dir).glob("*.[ch]")):
        for m in STAMP_RE.finditer(src.read_text(errors="replace")):
            path, expected = m.group("path"), m.group("sha")
            try:
                actual = file_sha256(resolve_portable(path))
            except OSError:
                raise ConfigError(str(src), path, "stale generated source: its input is missing; "
                                  "regenerate (make firmware)") from None
            if actual != expected:
                raise ConfigError(str(src), path, f"stale generated source: made from sha256 {expected[:12]}…, "
                                  f"the file is now {actual[:12]}…; regenerate (make firmware)")
            checked += 1
    return checked


def _run(cmd: Sequence[str], what: str) -> None:
    proc = subprocess.run(list(cmd), capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        first = (proc.stderr.strip() or proc.stdout.strip() or f"exit {proc.returncode}").splitlines()[0]
        raise BuildError(f"{what}: {first}")


def build(source_dir: str | Path, cc: str | None = None) -> tuple[Path, Path]:
    """Check the stamps, compile the library and the harness into ``source_dir``; returns
    (library, harness)."""
    src_dir = Path(source_dir)
    sources = sorted(p for p in src_dir.glob("*.c") if p.name != HARNESS_SOURCE)
    if not sources or not (src_dir / HARNESS_SOURCE).is_file():
        raise BuildError(f"{src_dir}: no generated firmware sources (run make firmware)")
    check_stamps(src_dir)
    compiler = find_compiler(cc)
    with tempfile.TemporaryDirectory(prefix=".build.", dir=src_dir) as tmp:
        objects = []
        for src in sources:
            obj = Path(tmp) / (src.stem + ".o")
            _run([compiler, *C_FLAGS, "-I", str(src_dir), "-c", str(src), "-o", str(obj)], str(src))
            objects.append(str(obj))
        lib_tmp = Path(tmp) / LIBRARY
        _run(["ar", "rcs", str(lib_tmp), *objects], str(src_dir / LIBRARY))
        harness_tmp = Path(tmp) / HARNESS
        _run([compiler, *C_FLAGS, "-I", str(src_dir), str(src_dir / HARNESS_SOURCE), str(lib_tmp), *LINK_LIBS,
              "-o", str(harness_tmp)], str(src_dir / HARNESS_SOURCE))
        lib, harness = src_dir / LIBRARY, src_dir / HARNESS
        os.replace(lib_tmp, lib)
        os.replace(harness_tmp, harness)
    return lib, harness


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m firmware_model.cbuild", description=__doc__.splitlines()[0])
    ap.add_argument("source_dir")
    ap.add_argument("--cc", default=None, help="C compiler (default: $CC or gcc)")
    args = ap.parse_args(argv)
    try:
        lib, harness = build(args.source_dir, args.cc)
    except (ConfigError, BuildError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"built {lib} and {harness}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
