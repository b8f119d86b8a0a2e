"""The nodes of a graph as child processes: start, watch, stop, with nothing left behind.

Each node runs in a session of its own (a terminal's Ctrl-C reaches the demo only, which stops
the nodes in order) with its output in LOG_DIR/NAME.log. SIGTERM (a CI cancel, `timeout`) and
SIGHUP (a closed terminal) end a run as Ctrl-C does, once :func:`raise_on_stop_signals` is
installed: the main thread gets :class:`StopSignal`, and :meth:`NodeProcesses.stop` ends every
node.
"""

import os
import signal
import subprocess
import time
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_prefix

# A CI cancel or `timeout` sends SIGTERM, a closed terminal SIGHUP: both end the run as Ctrl-C.
STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)
STOP_TIMEOUT_S = 10.0           # from SIGINT to SIGKILL for a node that does not exit


class NodeProcessError(Exception):
    """A node could not start or exited; the message names it and its log (one line)."""


class StopSignal(Exception):
    """SIGTERM or SIGHUP arrived (its name is the message); the run stops as on Ctrl-C."""


def _raise_stop_signal(signum, _frame) -> None:
    # Once: a second signal must not cut the shutdown of the nodes short.
    for stop_signal in STOP_SIGNALS:
        signal.signal(stop_signal, signal.SIG_IGN)
    raise StopSignal(signal.Signals(signum).name)


def raise_on_stop_signals() -> None:
    """From now on SIGTERM and SIGHUP raise StopSignal in the main thread, and SIGINT raises
    KeyboardInterrupt even when the process started with it ignored (a shell without job control
    starts a `cmd &` so, and Python then leaves it ignored: `kill -INT` did nothing)."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    for stop_signal in STOP_SIGNALS:
        signal.signal(stop_signal, _raise_stop_signal)


class NodeProcesses:
    """The graph's nodes as child processes, logs in ``log_dir``."""

    def __init__(self, log_dir: Path):
        self._log_dir = log_dir
        self._procs = {}

    def start(self, package: str, executable: str, ros_args: list, name: str = '') -> None:
        """Start ``executable`` of ``package`` with ``--ros-args *ros_args``; ``name`` (default:
        the executable) keys its log and errors."""
        name = name or executable
        try:
            exe = Path(get_package_prefix(package)) / 'lib' / package / executable
        except PackageNotFoundError:
            exe = None
        if exe is None or not exe.exists():
            raise NodeProcessError(f'{package} {executable}: not installed '
                                   f'(run ./scripts/setup.sh)')
        log = open(self._log_dir / f'{name}.log', 'w')
        self._procs[name] = (subprocess.Popen(
            [str(exe), '--ros-args', *ros_args], stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True), log)

    def check_alive(self) -> None:
        """NodeProcessError naming the first node that exited, with the tail of its log."""
        for name, (proc, _) in self._procs.items():
            code = proc.poll()
            if code is not None:
                log = self._log_dir / f'{name}.log'
                tail = log.read_text().strip().splitlines()[-3:]
                raise NodeProcessError(f'node {name} exited with code {code}: '
                                       f'{" | ".join(tail)} (log: {log})')

    def stop(self) -> None:
        """SIGINT to every node's process group, SIGKILL to what is left after STOP_TIMEOUT_S.
        Ctrl-C and the stop signals are held until it is done: an interrupted stop would leave
        nodes running in their own sessions, where no terminal signal reaches them."""
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, *STOP_SIGNALS})
        try:
            for proc, _ in self._procs.values():
                if proc.poll() is None:
                    os.killpg(proc.pid, signal.SIGINT)
            deadline = time.monotonic() + STOP_TIMEOUT_S
            for proc, log in self._procs.values():
                try:
                    proc.wait(timeout=max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
                log.close()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
