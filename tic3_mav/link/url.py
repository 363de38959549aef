"""Connection URLs in MAVSDK's form, parsed once and mapped to both transports.

Both transports take the same strings, MAVSDK's connection-URL syntax:

=====================================  ==================================  ===========================
URL (``--connect``)                    meaning                             pymavlink / MAVProxy string
=====================================  ==================================  ===========================
``udpin://127.0.0.1:14550``            listen on this UDP address; the     ``udpin:127.0.0.1:14550``
                                       vehicle sends to it (SITL, radios)
``udpout://192.168.1.10:14550``        send to the vehicle at this UDP     ``udpout:192.168.1.10:14550``
                                       address (it answers to our port)
``tcpout://127.0.0.1:5760``            connect to a TCP server (ArduPilot  ``tcp:127.0.0.1:5760``
                                       SITL serves TCP 5760 + 10·i)
``tcpin://0.0.0.0:5760``               accept one TCP connection            ``tcpin:0.0.0.0:5760``
``serial:///dev/ttyUSB0:57600``        serial port at this baud rate       ``/dev/ttyUSB0`` + ``baud=57600``
=====================================  ==================================  ===========================

MAVSDK's older aliases are accepted too: ``udp://`` means ``udpin://``, ``tcp://`` means ``tcpout://``.
An empty UDP-in host (``udpin://:14550``) listens on all interfaces, as MAVSDK does. For people coming
from MAVProxy the pymavlink strings in the last column are accepted as well (``tcp:127.0.0.1:5760``,
``udpin:0.0.0.0:14550``, ...; ``udp:`` is ``udpin:``) and mean the same.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from tic3_mav.errors import LinkError

#: The schemes we accept, with MAVSDK's older aliases mapped to their modern names.
_SCHEMES = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcpout": "tcpout", "tcp": "tcpout",
            "tcpin": "tcpin", "serial": "serial"}


@dataclass(frozen=True)
class Endpoint:
    """One parsed connection URL. ``host``/``port`` for network schemes; ``device``/``baud`` for serial."""

    url: str
    scheme: str  # udpin | udpout | tcpout | tcpin | serial
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def mavsdk_url(self) -> str:
        """The URL in the modern MAVSDK spelling (aliases resolved)."""
        if self.scheme == "serial":
            return f"serial://{self.device}:{self.baud}"
        return f"{self.scheme}://{self.host}:{self.port}"

    @property
    def pymavlink_string(self) -> str:
        """The equivalent ``mavutil.mavlink_connection`` / MAVProxy ``--master`` string (serial: the device;
        pass ``baud=`` separately)."""
        if self.scheme == "serial":
            return self.device
        prefix = {"udpin": "udpin", "udpout": "udpout", "tcpout": "tcp", "tcpin": "tcpin"}[self.scheme]
        host = self.host or "0.0.0.0"
        return f"{prefix}:{host}:{self.port}"

    def __str__(self) -> str:
        return self.mavsdk_url


_NET_RE = re.compile(r"^(?P<host>\[[^\]]*\]|[^:/\[\]]*):(?P<port>[0-9]+)$")
_PYMAVLINK_RE = re.compile(r"^(?P<scheme>udpin|udpout|udp|tcp|tcpin):(?P<rest>[^/].*)$")
_SERIAL_RE = re.compile(r"^(?P<device>.+):(?P<baud>[0-9]+)$")


def parse_url(url: str) -> Endpoint:
    """Parse a MAVSDK-style connection URL; raises :class:`LinkError` naming the bad part."""
    text = url.strip()
    scheme, sep, rest = text.partition("://")
    if not sep:
        m = _PYMAVLINK_RE.match(text)
        if m:
            scheme, sep, rest = m.group("scheme"), "://", m.group("rest")
    if not sep:
        raise LinkError(f"connection URL {url!r} has no scheme; use e.g. udpin://127.0.0.1:14550, "
                        "udpout://HOST:PORT, tcpout://HOST:PORT or serial:///dev/ttyUSB0:57600")
    canonical = _SCHEMES.get(scheme.lower())
    if canonical is None:
        raise LinkError(f"connection URL {url!r}: unknown scheme {scheme!r} "
                        f"(known: {', '.join(sorted(set(_SCHEMES)))})")
    if canonical == "serial":
        m = _SERIAL_RE.match(rest)
        if not m or not m.group("device"):
            raise LinkError(f"connection URL {url!r}: serial URLs are serial://DEVICE:BAUD, "
                            "e.g. serial:///dev/ttyUSB0:57600")
        baud = int(m.group("baud"))
        if not 0 < baud <= 20_000_000:
            raise LinkError(f"connection URL {url!r}: baud rate must be between 1 and 20,000,000")
        return Endpoint(url=text, scheme="serial", device=m.group("device"), baud=baud)
    m = _NET_RE.match(rest)
    if not m:
        raise LinkError(f"connection URL {url!r}: expected {canonical}://HOST:PORT")
    host = m.group("host").strip("[]")
    port = int(m.group("port"))
    if not 0 < port < 65536:
        raise LinkError(f"connection URL {url!r}: port {port} is outside 1..65535")
    if not host:
        if canonical in ("udpout", "tcpout"):
            raise LinkError(f"connection URL {url!r}: {canonical} needs the vehicle's host address")
        host = "0.0.0.0"
    return Endpoint(url=text, scheme=canonical, host=host, port=port)
