"""Which build of the firmware the ECU runs: the Python reference or the generated C (DESIGN.md §5).

One job: map the daemon's ``firmware`` setting (config/daemon.yaml, ``savgs replay --firmware``,
``savgs bench timing --firmware``) to the two parts that differ between the builds, so that
everything else of the cycle (validity, state machine, supervisor, limits: ``daemon.ecu``) is
the same code on both:

- the control law's factory (``FIRMWARE_FACTORIES``): ``firmware_model.step:load_control_law``
  (the Python step, the reference) or ``firmware_model.c_law:load_c_control_law`` (the C step
  generated from the same artifact, float32/float64 as firmware.yaml says, §4.1 eq. 23-24);
  an explicit ``control_law.factory`` in the config overrides it;
- the frame codec ``EcuCore`` decodes and encodes with (``firmware_codec``): the cantools
  codec (``dbc.codec.Codec``) or the same codec with its frames packed and unpacked by the C
  from ``cantools generate_c_source`` (``dbc.ccodec.CWireCodec``).

Both C parts are held equal to the Python ones by tests (tests/test_cfirmware.py,
tests/test_ccodec.py, tests/test_firmware_switch.py). A C build that is missing or stale is
refused with one line naming the extension file and the command that rebuilds it.
"""

from __future__ import annotations

from typing import Literal

from common.config import ConfigError
from dbc.codec import Codec, DbcError
from firmware_model.c_law import FIRMWARES

Firmware = Literal["python", "c"]   # = firmware_model.c_law.FIRMWARES
FIRMWARE_FACTORIES: dict[str, str] = {"python": "firmware_model.step:load_control_law",
                                      "c": "firmware_model.c_law:load_c_control_law"}


def check_firmware(firmware: str, source: str, field: str = "firmware") -> Firmware:
    """``firmware`` if it names a build; ``ConfigError`` naming ``source`` and ``field`` otherwise."""
    if firmware not in FIRMWARES:
        raise ConfigError(source, field, f"must be one of {list(FIRMWARES)}, got {firmware!r}")
    return firmware   # type: ignore[return-value]


def law_factory(firmware: str, configured: str | None) -> str:
    """The ``module:function`` that builds each corner's law: ``configured`` if set, else the build's own."""
    return configured if configured is not None else FIRMWARE_FACTORIES[firmware]


def firmware_codec(firmware: str, codec: Codec, source: str, field: str = "firmware") -> Codec:
    """The codec the ECU cycle runs with for ``firmware``: ``codec`` itself (python) or its C twin (c).
    ``ConfigError`` (file ``source``, ``field``) if the C codec is missing, stale, or built from another DBC."""
    if check_firmware(firmware, source, field) == "python":
        return codec
    from dbc.ccodec import load_c_wire_codec  # the cffi extension: only loaded for the C build

    try:
        return load_c_wire_codec(codec)
    except DbcError as exc:
        raise ConfigError(source, field, f"c: {exc}") from None
