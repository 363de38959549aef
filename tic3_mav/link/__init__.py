"""Mission transfer to vehicles over MAVLink: one interface, two transports.

* ``via="mavsdk"`` (default): MAVSDK 4.x's MissionRaw plugin (native library).
* ``via="pymavlink"``: our own client of the MAVLink mission protocol on pymavlink's codec; the only one
  that signs (MAVLink 2 signing) and offers a raw-traffic ``tap``.

Entry points: :func:`upload`, :func:`download`, :func:`verify`, :func:`start`, :func:`clear`,
:func:`open_session`. Connection URLs are MAVSDK's (:mod:`tic3_mav.link.url`). Every failure is a
:class:`~tic3_mav.errors.LinkError` subclass from :mod:`tic3_mav.link.types`.
"""

from tic3_mav.errors import LinkError
from tic3_mav.link.signing import key_from_passphrase, load_signing_key
from tic3_mav.link.transfer import Downloaded, clear, download, open_session, start, upload, verify
from tic3_mav.link.types import (
    VIAS,
    CommandError,
    FenceNotSupportedError,
    ItemRejectedError,
    LinkLostError,
    NoHeartbeatError,
    SigningError,
    SysidMismatchError,
    TransferProgress,
    TransferResult,
    VehicleInfo,
    VerificationError,
)
from tic3_mav.link.url import Endpoint, parse_url

__all__ = [
    "VIAS", "CommandError", "Downloaded", "Endpoint", "FenceNotSupportedError", "ItemRejectedError",
    "LinkError", "LinkLostError", "NoHeartbeatError", "SigningError", "SysidMismatchError", "TransferProgress",
    "TransferResult", "VehicleInfo", "VerificationError", "clear", "download", "key_from_passphrase",
    "load_signing_key", "open_session", "parse_url", "start", "upload", "verify",
]
