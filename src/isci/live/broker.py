"""A local MQTT broker for tests and benchmarks (127.0.0.1, a free port, a subprocess).

``mosquitto`` when it is on ``PATH``, otherwise the pure-Python ``amqtt`` broker (the test
extras). :class:`LocalBroker` writes a configuration file to a temporary folder, starts the
broker, waits (bounded) until its port accepts connections, and stops it on
:meth:`LocalBroker.stop` (terminate, then kill after a bounded wait). :meth:`restart` stops
and starts it on the same port (the broker-loss test).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["LocalBroker", "available_brokers", "free_port"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _have_amqtt() -> bool:
    try:
        import amqtt  # noqa: F401
    except ImportError:
        return False
    return True


def available_brokers() -> list[str]:
    """Broker kinds usable here, preferred first: ``"mosquitto"``, ``"amqtt"``."""
    out = []
    if shutil.which("mosquitto") or Path("/usr/sbin/mosquitto").exists():
        out.append("mosquitto")
    if _have_amqtt():
        out.append("amqtt")
    return out


def _mosquitto_bin() -> str:
    return shutil.which("mosquitto") or "/usr/sbin/mosquitto"


class LocalBroker:
    """A broker subprocess on 127.0.0.1.

    Parameters
    ----------
    kind : {"mosquitto", "amqtt"} or None
        None: the first of :func:`available_brokers`.
    users : dict, optional
        ``{user: password}``; when given, anonymous clients are refused (mosquitto only).
    """

    def __init__(self, kind: str | None = None, users: dict | None = None):
        kinds = available_brokers()
        if kind is None:
            if not kinds:
                raise RuntimeError("no MQTT broker: install mosquitto or the amqtt package")
            kind = kinds[0]
        if kind not in kinds:
            raise RuntimeError(f"broker {kind} is not available here")
        if users and kind != "mosquitto":
            raise RuntimeError("password files are set up for mosquitto only")
        self.kind = kind
        self.users = users
        self.port = free_port()
        self._dir = tempfile.TemporaryDirectory(prefix="isci-broker-")
        self.proc: subprocess.Popen | None = None
        self._write_config()

    @property
    def url(self) -> str:
        return f"mqtt://127.0.0.1:{self.port}"

    def _write_config(self) -> None:
        d = Path(self._dir.name)
        if self.kind == "mosquitto":
            import pwd

            # run as the current user: started as root, mosquitto would otherwise drop to
            # user "mosquitto", which cannot read the private temporary folder
            lines = [f"user {pwd.getpwuid(os.getuid()).pw_name}",
                     f"listener {self.port} 127.0.0.1", "persistence false", "log_dest stderr",
                     "log_type error", "max_queued_messages 100000"]
            if self.users:
                pw = d / "passwd"
                pw.write_text("".join(f"{u}:{p}\n" for u, p in self.users.items()))
                os.chmod(pw, 0o600)
                subprocess.run([shutil.which("mosquitto_passwd") or "/usr/bin/mosquitto_passwd", "-U", str(pw)],
                               check=True, capture_output=True, timeout=30)
                lines += ["allow_anonymous false", f"password_file {pw}"]
            else:
                lines.append("allow_anonymous true")
            (d / "mosquitto.conf").write_text("\n".join(lines) + "\n")
            self._cmd = [_mosquitto_bin(), "-c", str(d / "mosquitto.conf")]
        else:
            (d / "amqtt.yaml").write_text(
                "listeners:\n  default:\n    type: tcp\n    bind: 127.0.0.1:%d\n    max_connections: 50\n"
                "plugins:\n  amqtt.plugins.authentication.AnonymousAuthPlugin:\n    allow_anonymous: true\n"
                % self.port)
            code = ("import sys; sys.argv = ['amqtt', '-c', sys.argv[1]]; "
                    "from amqtt.scripts.broker_script import main; main()")
            self._cmd = [sys.executable, "-c", code, str(d / "amqtt.yaml")]

    def start(self, timeout_s: float = 15.0) -> "LocalBroker":
        self.proc = subprocess.Popen(self._cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                     stdin=subprocess.DEVNULL)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode(errors="replace")[-500:]
                raise RuntimeError(f"{self.kind} exited with {self.proc.returncode}: {err}")
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    return self
            except OSError:
                time.sleep(0.05)
        self.stop()
        raise RuntimeError(f"{self.kind} did not listen on 127.0.0.1:{self.port} within {timeout_s} s")

    def stop(self) -> None:
        p, self.proc = self.proc, None
        if p is None:
            return
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)
        if p.stderr:
            p.stderr.close()

    def kill(self) -> None:
        """Kill the broker at once (SIGKILL): the clients see the connection drop."""
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait(timeout=5)
            if self.proc.stderr:
                self.proc.stderr.close()
            self.proc = None

    def restart(self) -> None:
        self.stop()
        self.start()

    def close(self) -> None:
        self.stop()
        self._dir.cleanup()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()
