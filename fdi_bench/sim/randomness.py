"""The random streams of a run: public ones from its seed alone, held-out ones keyed by a
secret salt.

A public stream is numpy's PCG64 seeded by ``SeedSequence(entropy)`` (the seed and which
stream): anyone can rebuild it, which is what reproducing the paper needs, and what a
contestant can search for in its measurements. A held-out stream is seeded by
HMAC-SHA256 of the salt over the stream's identity (its public entropy and the content
of the scenario it belongs to): without the salt there is no seed to search, no noise to
subtract, and no two records share noise.
"""

from __future__ import annotations

import hashlib
import hmac
import json
from collections.abc import Sequence

import numpy as np

__all__ = ["SALT_BITS", "generator", "parse_salt", "salt_bytes", "salt_digest"]

SALT_BITS = 128  # the least a held-out salt may have: no search can cover it


def salt_bytes(salt: int) -> bytes:
    """The HMAC key of a salt (its big-endian bytes)."""
    return salt.to_bytes(max(1, (salt.bit_length() + 7) // 8), "big")


def salt_digest(salt: int) -> str:
    """A name of the salt that reveals nothing of it (record keys carry this, never the
    salt itself)."""
    return hashlib.sha256(b"fdi-bench held-out salt:" + salt_bytes(salt)).hexdigest()[:32]


def generator(
    entropy: Sequence[int], salt: int | None = None, content: dict | None = None
) -> np.random.Generator:
    """The generator of one stream: public from ``entropy``; with ``salt``, keyed by it
    over ``entropy`` and the scenario ``content`` the stream belongs to."""
    if salt is None:
        return np.random.Generator(np.random.PCG64(np.random.SeedSequence(list(entropy))))
    identity = json.dumps([list(map(int, entropy)), content], sort_keys=True, default=str)
    key = hmac.new(salt_bytes(int(salt)), identity.encode(), hashlib.sha256).digest()
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(int.from_bytes(key))))


def parse_salt(text: str) -> int:
    """A held-out salt written as hexadecimal digits (``0x`` optional, whitespace
    ignored), of at least :data:`SALT_BITS` bits.

    Raises
    ------
    ValueError
        If it is not hexadecimal or is shorter.
    """
    digits = "".join(str(text).split()).lower().removeprefix("0x")
    if not digits or any(c not in "0123456789abcdef" for c in digits):
        raise ValueError("must be hexadecimal digits, e.g. from "
                         "'openssl rand -hex 16'")  # fmt: skip
    if len(digits) * 4 < SALT_BITS:
        raise ValueError(f"must have at least {SALT_BITS} bits ({SALT_BITS // 4} hex digits),"
                         f" got {len(digits) * 4}: a shorter salt can be searched")  # fmt: skip
    return int(digits, 16)
