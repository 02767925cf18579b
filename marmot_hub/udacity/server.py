"""`marmot serve`: the Socket.IO server the Udacity simulator drives against (ase22's drive loop,
with our models, online monitors and LeRobot recording).

One simulator at a time: a second connection is refused while one is connected. When a simulator
that has driven `max_laps` laps disconnects (ThirdEye's simulator stops after MAX_LAPS), the
server stops; so does it on SIGINT or SIGTERM, after writing the lap driven so far.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from marmot_hub.errors import MarmotError
from marmot_hub.udacity.session import DriveSession, LapRecorder, RecordingLabel

DEFAULT_PORT = 4567  # where the simulator connects
LISTENING = "listening on"


@dataclass
class ServeConfig:
    model: Path  # a driving model folder (RUN/models/NAME: its run's companions serve the monitors)
    monitors: list[str] = field(default_factory=list)  # names or module:factory; the first one fills `uncertainty`
    threshold_from: Path | None = None  # a finished run: RUN/metrics.json's thresholds (none: scores, no alarms)
    record: Path | None = None
    resume: bool = False  # append to an existing recording
    label: RecordingLabel = field(default_factory=RecordingLabel)
    host: str = "0.0.0.0"
    port: int = DEFAULT_PORT
    max_laps: int = 1  # ThirdEye's MAX_LAPS
    torch_threads: int = 1  # batch-1 inference: p99 through the server 12 ms with one thread, 23 ms with two
                            # (2 cores), and the simulator keeps a core


def thresholds(run: Path) -> dict[str, float]:
    """The monitors' alarm thresholds of a finished (evaluated) run."""
    file = Path(run) / "metrics.json"
    try:
        found = json.loads(file.read_text()).get("thresholds")
    except FileNotFoundError:
        raise MarmotError(f"{file}: missing (run `marmot evaluate --run {run}` first)") from None
    except (OSError, ValueError, AttributeError) as exc:
        raise MarmotError(f"{file}: unreadable metrics ({exc})") from None
    if not isinstance(found, dict):
        raise MarmotError(f"{file}: no 'thresholds' object")
    return found


def live_monitors(config: ServeConfig) -> list:
    """The monitors watching the served model, online, with their run's thresholds."""
    from marmot_hub.monitors import LiveMonitor, MonitorContext, build_monitor

    limits = thresholds(config.threshold_from) if config.threshold_from is not None else {}
    context = MonitorContext(config.model.parent, config.model.name)
    live = []
    for spec in config.monitors:
        monitor = build_monitor(spec, context)
        if limits and not isinstance(limits.get(monitor.name), (int, float)):
            raise MarmotError(f"{config.threshold_from / 'metrics.json'}: no threshold for monitor {monitor.name}")
        live.append(LiveMonitor(monitor, float(limits.get(monitor.name, float("inf")))))
    return live


def unmask(data: bytes, mask, length: int | None = None, offset: int = 0) -> bytes:
    """XOR of a websocket payload with its 4-byte client mask, starting `offset` bytes into the
    frame: eventlet's `RFC6455WebSocket._apply_mask`, which does it byte by byte in Python (6 ms of
    the 10 ms a simulator frame took through the server), done with numpy."""
    length = len(data) if length is None else length
    key = np.resize(np.roll(np.asarray(mask, np.uint8), -(offset % 4)), length)
    return (np.frombuffer(data, np.uint8, count=length) ^ key).tobytes()


def serve(case, config: ServeConfig) -> list[DriveSession]:
    """Serve simulators until one has driven max_laps laps (or a signal); the sessions served."""
    import torch

    from marmot_hub.models import load_model

    torch.set_num_threads(config.torch_threads)
    model = load_model(config.model)
    if not model.drives:
        raise MarmotError(f"{config.model}: a {model.architecture} cannot drive; give a driving model folder")
    monitors = live_monitors(config)
    if config.record is not None and config.record.exists() and not config.resume:
        raise MarmotError(f"{config.record}: exists; pass --resume to append laps to it, or record into a new folder")
    with warnings.catch_warnings():  # eventlet says it is deprecated: python-engineio 3's websocket needs it (or gevent)
        warnings.simplefilter("ignore")
        import eventlet
        import eventlet.websocket
        import eventlet.wsgi
        import socketio
    eventlet.websocket.RFC6455WebSocket._apply_mask = staticmethod(unmask)
    try:
        listener = eventlet.listen((config.host, config.port))
    except OSError as exc:
        raise MarmotError(f"{config.host}:{config.port}: cannot listen ({exc.strerror})") from None
    label = RecordingLabel(**{**config.label.__dict__, "driver": config.model.name})
    recorder = LapRecorder(config.record, case, label, resume=config.resume) if config.record is not None else None

    sio = socketio.Server(async_mode="eventlet", async_handlers=False)  # frames handled in arrival order
    bar = tqdm(desc="serve", unit="frame", file=sys.stderr)
    sessions: list[DriveSession] = []
    state = {"sid": None, "stop": eventlet.event.Event()}

    def log(line: str) -> None:
        tqdm.write(f"marmot serve: {line}", file=sys.stderr)

    @sio.on("connect")
    def connect(sid, environ):
        if state["sid"] is not None:
            log(f"refused a second simulator ({environ.get('REMOTE_ADDR')}) while one is connected")
            return False
        state["sid"] = sid
        sessions.append(DriveSession(case, model, monitors, recorder, config.max_laps, log))
        log(f"simulator connected ({environ.get('REMOTE_ADDR')})")
        sio.emit("steer", sessions[-1].connect(), room=sid)

    @sio.on("telemetry")
    def telemetry(sid, data):
        if sid != state["sid"]:
            return
        session = sessions[-1]
        event, reply = session.telemetry(data)
        sio.emit(event, reply, room=sid)
        bar.update()
        if session.frame % 15 == 0:
            bar.set_postfix_str(f"lap {session.lap} OBEs {session.obes} alarms {session.alarms}", refresh=False)

    @sio.on("disconnect")
    def disconnect(sid):
        if sid != state["sid"]:
            return
        session, state["sid"] = sessions[-1], None
        session.close()
        log(f"simulator disconnected after {session.frame} frames, {session.laps_seen} lap(s), {session.obes} OBE(s), "
            f"{session.alarms} alarm(s); {session.latency()}")
        if session.done:
            stop()

    def stop(*_):  # a signal (or the last lap) ends the serving; no exception is raised into eventlet's hub
        if not state["stop"].ready():
            state["stop"].send()

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    worker = eventlet.spawn(eventlet.wsgi.server, listener, socketio.WSGIApp(sio), log_output=False)
    log(f"{LISTENING} ws://{config.host}:{listener.getsockname()[1]} for the simulator "
        f"(model {config.model.name}, monitors {', '.join(m.monitor.name for m in monitors) or 'none'})")
    try:
        state["stop"].wait()
        if state["sid"] is not None:
            log("stopped with the simulator connected; keeping the lap driven so far")
            sessions[-1].close()
            state["sid"] = None
    finally:
        worker.kill()
        listener.close()
        bar.close()
        if recorder is not None:
            written = recorder.close()
            log(f"recorded {len(written)} lap(s) into {config.record}")
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return sessions


def start_server(args: list[str], log: Path, timeout: float = 180.0) -> tuple[subprocess.Popen, int]:
    """`marmot serve ARGS` on a free local port in a new process, its output into `log`; (process,
    port) once it listens (tests and `marmot bench serve` use it)."""
    with open(log, "w") as out:
        process = subprocess.Popen([sys.executable, "-m", "marmot_hub.cli", "serve", *args, "--host", "127.0.0.1",
                                    "--port", "0"], stdout=out, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = re.search(rf"{LISTENING} ws://[\d.]+:(\d+)", Path(log).read_text())
        if found:
            return process, int(found[1])
        if process.poll() is not None:
            raise MarmotError(f"marmot serve exited with {process.returncode}: {Path(log).read_text()[-2000:]}")
        time.sleep(0.2)
    process.kill()
    raise MarmotError(f"marmot serve did not listen within {timeout:g} s: {Path(log).read_text()[-2000:]}")
