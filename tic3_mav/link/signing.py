"""MAVLink 2 message-signing keys: the ``--signing-key FILE`` format.

A key file is one of:

* exactly 32 bytes: the raw secret key (what ``SETUP_SIGNING.secret_key`` carries), or
* a text file whose first line (surrounding whitespace removed) is a passphrase; the key is
  SHA-256(passphrase as UTF-8), exactly what MAVProxy's ``signing setup PASSPHRASE`` installs, so a
  vehicle set up from MAVProxy accepts our packets with the same passphrase.

A 32-character passphrase written without a trailing newline would read as a raw key: end passphrase
files with a newline (``echo 'my passphrase' > key.txt`` does).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from tic3_mav.errors import LinkError

KEY_LENGTH_BYTES = 32


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte secret key for a passphrase (SHA-256, as MAVProxy's signing module does)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_signing_key(path: str | Path) -> bytes:
    """Read a signing key file (raw 32 bytes, or a passphrase line); raises :class:`LinkError` if unusable."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise LinkError(f"signing key file {p}: cannot read it ({e.strerror or e})") from None
    if len(data) == KEY_LENGTH_BYTES:
        return data
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise LinkError(f"signing key file {p}: {len(data)} bytes of binary data; a raw key must be exactly "
                        f"{KEY_LENGTH_BYTES} bytes, a passphrase file UTF-8 text") from None
    lines = text.splitlines()
    passphrase = lines[0].strip() if lines else ""
    if not passphrase:
        raise LinkError(f"signing key file {p}: empty; write a passphrase on the first line "
                        f"or {KEY_LENGTH_BYTES} raw key bytes")
    return key_from_passphrase(passphrase)
