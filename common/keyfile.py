"""Key files: one hex string, blank lines and ``#`` comments ignored (the SecOC key, ``dbc.secoc``;
the diagnostics' SecurityAccess secret, ``daemon.diagnostics.security``).

One job: read such a file into bytes, or raise a ``ConfigError`` naming the file. What a caller
needs beyond that (a length, private permissions) it checks itself.
"""

from __future__ import annotations

from pathlib import Path

from common.config import ConfigError

COMMENT = "#"


def read_hex_key(path: str | Path, what: str) -> bytes:
    """The bytes of the hex string in key file ``path`` (``what``: the key's name in messages)."""
    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) else str(exc)
        raise ConfigError(str(p), "", f"cannot read the {what} file: {reason}") from None
    hex_text = "".join(line.split(COMMENT, 1)[0].strip() for line in text.splitlines())
    try:
        key = bytes.fromhex(hex_text)
    except ValueError:
        raise ConfigError(str(p), "", f"{what} file must hold one hex string") from None
    if not key:
        raise ConfigError(str(p), "", f"{what} file is empty")
    return key
