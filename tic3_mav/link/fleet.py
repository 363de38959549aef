"""Mission transfer to a whole fleet at once: every vehicle in parallel, each over its own connection.

:func:`upload_fleet` and :func:`start_fleet` are what ``tic3 simulate`` (open-loop and closed-loop) and
``tic3 fly`` use; each vehicle's transfer is :func:`tic3_mav.link.upload` / :func:`tic3_mav.link.start`.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from tic3_mav.errors import LinkError
from tic3_mav.link.transfer import start, upload
from tic3_mav.link.types import TapFn, TransferResult
from tic3_mav.mission import Mission


class FleetTransferError(LinkError):
    """One vehicle's transfer failed; ``vehicle`` names it and the message says why."""

    def __init__(self, vehicle: str, cause: LinkError) -> None:
        self.vehicle = vehicle
        self.cause = cause
        super().__init__(f"{vehicle}: {cause}")


def upload_fleet(missions: Sequence[Mission], urls: Mapping[str, str], *, via: str = "pymavlink",
                 timeout_s: float = 15.0, tap_for: Callable[[str], TapFn | None] | None = None,
                 **options: Any) -> dict[str, TransferResult]:
    """Upload every mission (vehicle name -> its URL in ``urls``) in parallel, verified by download.

    ``tap_for(vehicle)`` gives a raw-traffic tap per vehicle (pymavlink transport only); ``options`` go to
    :func:`tic3_mav.link.upload` unchanged. Raises :class:`FleetTransferError` for the first vehicle that
    failed (the others' transfers are finished first); any other exception is re-raised as it is.
    """
    results: dict[str, TransferResult] = {}
    errors: dict[str, BaseException] = {}

    def one(m: Mission) -> None:
        try:
            tap = tap_for(m.vehicle) if (tap_for is not None and via == "pymavlink") else None
            results[m.vehicle] = upload(m, urls[m.vehicle], via=via, timeout_s=timeout_s, tap=tap, **options)
        except BaseException as e:  # re-raised below, in the caller's thread
            errors[m.vehicle] = e

    threads = [threading.Thread(target=one, args=(m,), name=f"upload-{m.vehicle}") for m in missions]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for m in missions:  # the first failure in mission order
        e = errors.get(m.vehicle)
        if isinstance(e, LinkError):
            raise FleetTransferError(m.vehicle, e) from None
        if e is not None:
            raise e
    return results


def start_fleet(missions: Sequence[Mission], urls: Mapping[str, str], *, via: str = "pymavlink",
                timeout_s: float = 15.0) -> None:
    """Arm and start every vehicle's mission, one after the other; :class:`FleetTransferError` on failure."""
    for m in missions:
        try:
            start(urls[m.vehicle], via=via, sysid=m.sysid, timeout_s=timeout_s)
        except LinkError as e:
            raise FleetTransferError(m.vehicle, e) from None
