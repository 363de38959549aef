"""A fleet of mock autopilots on one simulated clock, served by one background thread.

The clock advances in fixed steps of ``step_s`` simulated seconds. ``speedup=N`` runs simulated time N
times faster than the wall clock; ``speedup=None`` is lock-step as fast as possible: while any vehicle
moves, steps follow each other without waiting (only held back while a ground station has not read the
previous telemetry: TCP backpressure keeps the lock-step honest), and while every vehicle is idle the clock
runs at real time, so uploads and start commands see normal heartbeats. The MAVLink traffic is always
real: loopback sockets, one selector.

Use as a context manager; ``close()`` stops the thread and closes every socket::

    with Fleet([spec1, spec2], speedup=None) as fleet:
        print(fleet.urls())       # {'uav1': 'tcp:127.0.0.1:5760', ...}
        ...

``paused=True`` starts with the clock held at 0 (heartbeats, commands and mission transfers still work),
so several missions can be uploaded and started at the same simulated instant; ``resume()`` lets it run.
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from sim.autopilot import AutopilotOptions, MockAutopilot, Tap
from sim.transport import TcpChannel
from sim.vehicle import VehicleSpec
from sim.world import Wind
from tic3_mav.errors import Tic3Error

SITL_BASE_PORT = 5760
SITL_PORT_STEP = 10

#: Unsent bytes towards one peer above which lock-step pauses (the peer reads slower than we simulate).
BACKPRESSURE_BYTES = 16 * 1024
#: Wall time one loop iteration may spend stepping before it services the sockets again.
STEP_BUDGET_S = 0.01


class SimulationError(Tic3Error):
    """The simulation could not run (no free port, upload failed, vehicles never finished, ...)."""


def sitl_port_free(port: int, host: str = "127.0.0.1") -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def endpoints_for(n: int, *, base_port: int = SITL_BASE_PORT, host: str = "127.0.0.1", udp_gcs: str | None = None
                  ) -> list[tuple[str, ...]]:
    """Endpoint strings per vehicle: TCP ``base_port`` + 10·i (ArduPilot SITL's 5760 + 10·i; an error if one
    is taken), or free ports when ``base_port`` is 0; plus ``udpout:HOST:PORT`` to a ground station."""
    out = []
    for i in range(n):
        port = base_port + SITL_PORT_STEP * i if base_port else 0
        if port and not sitl_port_free(port, host):
            raise SimulationError(f"TCP port {port} on {host} is in use (another SITL or tic3 simulate?); "
                                  "stop it or choose other ports with --base-port (0 = any free port)")
        eps = [f"tcp:{host}:{port}"]
        if udp_gcs:
            eps.append(f"udpout:{udp_gcs}")
        out.append(tuple(eps))
    return out


class Fleet:
    """Mock vehicles sharing a clock. Thread-safe: public methods take the fleet lock."""

    def __init__(self, specs: Sequence[VehicleSpec], *,
                 options: AutopilotOptions | Sequence[AutopilotOptions] | None = None,
                 step_s: float = 0.1, speedup: float | None = 1.0, paused: bool = False, tap: Tap | None = None,
                 sim_time_limit_s: float | None = None, wind: Wind | None = None) -> None:
        if step_s <= 0:
            raise ValueError("step_s must be > 0")
        if speedup is not None and speedup <= 0:
            raise ValueError("speedup must be > 0 (or None for as fast as possible)")
        opts: list[AutopilotOptions]
        if options is None or isinstance(options, AutopilotOptions):
            opts = [options or AutopilotOptions()] * len(specs)
        else:
            opts = list(options)
            if len(opts) != len(specs):
                raise ValueError("one AutopilotOptions per vehicle")
        sysids = [s.sysid for s in specs]
        if len(set(sysids)) != len(sysids):
            raise ValueError(f"system ids must be unique, got {sysids}")
        self.step_s = float(step_s)
        self.speedup = speedup
        self.sim_time_limit_s = sim_time_limit_s
        self.t_s = 0.0
        self.steps = 0
        self._lock = threading.RLock()
        self._paused = paused
        self._hold_at: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._selector = selectors.DefaultSelector()
        self._anchor_wall = time.monotonic()
        self._anchor_sim = 0.0
        self.autopilots: list[MockAutopilot] = []
        self.error: BaseException | None = None
        #: Exceptions raised while handling a peer's packets (the fleet keeps running; tests assert none).
        self.handler_errors: list[str] = []
        try:
            for spec, o in zip(specs, opts, strict=True):
                ap = MockAutopilot(spec, o, tap=tap, wind=wind)
                self.autopilots.append(ap)
                for ep in ap.endpoints:
                    self._selector.register(ep.sock, selectors.EVENT_READ, (ap, ep))
        except BaseException:
            self._close_sockets()
            raise
        self._step_listeners: list[Callable[[Fleet], None]] = []

    # ------------------------------------------------------------------------------------- lifecycle
    def start(self) -> Fleet:
        if self._thread is None:
            self._anchor_wall = time.monotonic()
            self._anchor_sim = self.t_s
            self._thread = threading.Thread(target=self._run, name="tic3-sim-fleet", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop the thread and close every socket (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._close_sockets()

    def _close_sockets(self) -> None:
        for ap in self.autopilots:
            ap.close()
        with contextlib.suppress(Exception):
            self._selector.close()

    def __enter__(self) -> Fleet:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------------------------------- access
    def autopilot(self, name_or_sysid: str | int) -> MockAutopilot:
        for ap in self.autopilots:
            if name_or_sysid in (ap.spec.name, ap.spec.sysid):
                return ap
        raise KeyError(name_or_sysid)

    def urls(self) -> dict[str, str]:
        """Vehicle name -> its first endpoint (``tcp:127.0.0.1:PORT``)."""
        return {ap.spec.name: ap.urls[0] for ap in self.autopilots}

    def call(self, fn: Callable[[], Any]) -> Any:
        """Run ``fn`` under the fleet lock (safe against the fleet thread), return its result."""
        with self._lock:
            return fn()

    def pause(self) -> None:
        with self._lock:
            self._paused = True

    def hold_at(self, t_s: float | None) -> None:
        """Pause the clock by itself when it reaches ``t_s`` (simulated seconds, to the step); None cancels.

        Lets a ground station start a vehicle at an exact mission time even when the clock runs as fast as
        possible: wait for :attr:`paused`, send the commands, :meth:`resume`."""
        with self._lock:
            self._hold_at = t_s

    def resume(self) -> None:
        with self._lock:
            self._paused = False
            self._anchor_wall = time.monotonic()
            self._anchor_sim = self.t_s

    @property
    def paused(self) -> bool:
        return self._paused

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def wait_until(self, predicate: Callable[[Fleet], bool], *, timeout_s: float, poll_s: float = 0.02) -> bool:
        """Block until ``predicate(fleet)`` (evaluated under the lock) is true or the wall timeout passes."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self._lock:
                if predicate(self):
                    return True
            if self.error is not None:
                raise RuntimeError("fleet thread failed") from self.error
            time.sleep(poll_s)
        with self._lock:
            return predicate(self)

    # ------------------------------------------------------------------------------------------- loop
    def _backpressured(self) -> bool:
        for ap in self.autopilots:
            for ep in ap.endpoints:
                for ch in ep.channels:
                    if len(ch.backlog) > BACKPRESSURE_BYTES:
                        return True
        return False

    def _step_once(self) -> bool:
        """One step of every vehicle; False (and the clock paused) instead when a hold time is reached."""
        if self._hold_at is not None and self.t_s + self.step_s > self._hold_at + 1e-9:
            self._paused = True
            self._hold_at = None
            return False
        self.steps += 1
        self.t_s = self.steps * self.step_s
        for ap in self.autopilots:
            try:
                ap.step(self.step_s, self.t_s)
            except Exception as e:  # one vehicle's bug must not stop the others; tests assert none
                if len(self.handler_errors) < 100:
                    self.handler_errors.append(f"{ap.spec.name} step: {type(e).__name__}: {e}")
        return True

    def _advance(self, wall_s: float) -> bool:
        """Step the clock as the mode says; True when more steps are due right now (as-fast-as-possible)."""
        if self._paused:
            return False
        if self.sim_time_limit_s is not None and self.t_s >= self.sim_time_limit_s:
            return False
        # A pending hold (a vehicle waiting for its start time) counts as activity: get there fast.
        active = self._hold_at is not None or any(ap.active for ap in self.autopilots)
        if self.speedup is None and active:
            t_end = time.monotonic() + STEP_BUDGET_S
            while time.monotonic() < t_end:
                if self._backpressured():
                    return False
                if not self._step_once():
                    return False
                if self.sim_time_limit_s is not None and self.t_s >= self.sim_time_limit_s:
                    return False
            self._anchor_wall, self._anchor_sim = wall_s, self.t_s
            return True
        rate = 1.0 if self.speedup is None else self.speedup
        target = self._anchor_sim + (wall_s - self._anchor_wall) * rate
        n = 0
        while self.t_s + self.step_s <= target + 1e-9 and n < 2000:
            if not self._step_once():
                return False
            n += 1
        if n >= 2000:  # cannot keep up: re-anchor instead of accumulating debt
            self._anchor_wall, self._anchor_sim = wall_s, self.t_s
        return False

    def _next_step_wall_s(self) -> float:
        rate = 1.0 if self.speedup is None else self.speedup
        return self._anchor_wall + (self.t_s + self.step_s - self._anchor_sim) / rate

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                with self._lock:
                    more = self._advance(now)
                    for ap in self.autopilots:
                        ap.poll_wall(now)
                    for fn in self._step_listeners:
                        fn(self)
                    self._flush_all()
                    self._update_write_interest()
                if more:
                    timeout = 0.0
                elif self._paused:
                    timeout = 0.02
                else:
                    timeout = max(0.0, min(0.02, self._next_step_wall_s() - time.monotonic()))
                events = self._selector.select(timeout)
                with self._lock:
                    for key, mask in events:
                        try:
                            self._service(key, mask)
                        except Exception as e:  # a bad packet or peer must not take the vehicle down
                            if len(self.handler_errors) < 100:
                                self.handler_errors.append(f"{type(e).__name__}: {e}")
                    self._flush_all()
                    self._reap_closed()
        except BaseException as e:  # pragma: no cover - surfaced through wait_until / tests
            self.error = e

    def _flush_all(self) -> None:
        for ap in self.autopilots:
            for ep in ap.endpoints:
                for ch in ep.channels:
                    if ch.backlog:
                        ch.flush()

    def _service(self, key: selectors.SelectorKey, mask: int) -> None:
        ap, ep = key.data[0], key.data[1]
        ch = key.data[2] if len(key.data) > 2 else None
        if mask & selectors.EVENT_WRITE and isinstance(ch, TcpChannel):
            ch.flush()
        if mask & selectors.EVENT_READ:
            new = ep.on_readable(key.fileobj, ap.on_message)
            if new is not None:
                self._reap_closed()  # a closed client's fd may be reused by this one
                self._selector.register(new.sock, selectors.EVENT_READ, (ap, ep, new))
                ap.on_client()

    def _update_write_interest(self) -> None:
        for key in list(self._selector.get_map().values()):
            data = key.data
            if len(data) > 2:
                ch = data[2]
                want = selectors.EVENT_READ | (selectors.EVENT_WRITE if ch.backlog else 0)
                if key.events != want and not ch.closed:
                    self._selector.modify(key.fileobj, want, data)

    def _reap_closed(self) -> None:
        for key in list(self._selector.get_map().values()):
            data = key.data
            if len(data) > 2 and data[2].closed:
                with contextlib.suppress(KeyError, ValueError, OSError):
                    self._selector.unregister(key.fileobj)
