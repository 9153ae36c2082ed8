"""SecurityAccess (ISO 14229-1 §10.4, service 0x27) level 1: seed and key.

One job: the seed/key algorithm and the attempt counter. Seed: ``seed_bytes`` random bytes
(``os.urandom``), all zeros when the level is already unlocked (ISO 14229-1). Key: the first
``key_bytes`` bytes of HMAC-SHA256(secret, seed), the secret being the bytes of the hex string in
the key file (``security.key_file``; the shipped config/diagnostics_dev.key is a development secret,
to be replaced on a real unit). ``max_attempts`` invalid keys in a row lock the level for
``lockout_s`` (NRC 0x36 on the attempt that locks, 0x37 while locked).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import time
from collections.abc import Callable
from pathlib import Path

from common.keyfile import read_hex_key
from daemon.diagnostics.config import SecurityConfig


def read_secret(path: str | Path) -> bytes:
    """The secret of a key file: one hex string (blank lines and ``#`` comments ignored)."""
    return read_hex_key(path, "security key")


def compute_key(secret: bytes, seed: bytes, key_bytes: int) -> bytes:
    """The key a tester sends for ``seed`` (module docstring)."""
    return hmac.new(secret, seed, hashlib.sha256).digest()[:key_bytes]


class SeedKey:
    """State of one security level (module docstring)."""

    def __init__(self, config: SecurityConfig, secret: bytes, clock: Callable[[], float] = time.monotonic,
                 random_bytes: Callable[[int], bytes] = os.urandom) -> None:
        self._config = config
        self._secret = secret
        self._clock = clock
        self._random = random_bytes
        self.unlocked = False
        self._seed: bytes | None = None
        self._failures = 0
        self._locked_until = -float("inf")

    def lock(self) -> None:
        """Back to locked (session change, S3 timeout, reset); the attempt counter stays."""
        self.unlocked = False
        self._seed = None

    @property
    def delay_active(self) -> bool:
        return self._clock() < self._locked_until

    def request_seed(self) -> bytes:
        if self.unlocked:
            return bytes(self._config.seed_bytes)
        seed = self._random(self._config.seed_bytes)
        while not any(seed):                 # an all-zero seed means "already unlocked"
            seed = self._random(self._config.seed_bytes)
        self._seed = seed
        return seed

    def send_key(self, key: bytes) -> str | None:
        """None when accepted; else "sequence", "invalid" or "exceeded" (the NRC to send)."""
        if self._seed is None:
            return "sequence"
        expected = compute_key(self._secret, self._seed, self._config.key_bytes)
        self._seed = None
        if hmac.compare_digest(expected, bytes(key)):
            self.unlocked = True
            self._failures = 0
            return None
        self._failures += 1
        if self._failures >= self._config.max_attempts:
            self._failures = 0
            self._locked_until = self._clock() + self._config.lockout_s
            return "exceeded"
        return "invalid"
