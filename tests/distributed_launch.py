"""Launches ``evojax-rl train --distributed`` as N processes on 127.0.0.1, for the multi-process tests.

As a script it is one process of such a run: ``python distributed_launch.py ARGS...`` runs ``evojax_rl.cli.main``
with ARGS, after installing the test's fault, given by ``EVOJAX_RL_TEST_FAULT="KIND:PROCESS:GENERATION"``:
``signal`` (that process sends itself SIGTERM once the chunk ending at GENERATION has reported) or ``die``
(that process is killed there, SIGKILL, as a crashed host would be).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
FAULT = "EVOJAX_RL_TEST_FAULT"


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def environment(process: int, processes: int, port: int, devices: int = 1, fault: str | None = None,
                heartbeat_s: int = 30) -> dict:
    env = {key: value for key, value in os.environ.items() if not key.startswith(("SLURM_", "OMPI_"))}
    flags = [flag for flag in env.get("XLA_FLAGS", "").split() if "xla_force_host_platform_device_count" not in flag]
    env.update(JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}", JAX_NUM_PROCESSES=str(processes),
               JAX_PROCESS_ID=str(process), EVOJAX_RL_HEARTBEAT_TIMEOUT_S=str(heartbeat_s),
               XLA_FLAGS=" ".join(flags + [f"--xla_force_host_platform_device_count={devices}"]),
               JAX_PLATFORMS="cpu")
    env.pop(FAULT, None)
    if fault is not None:
        env[FAULT] = fault
    return env


def launch(args: list[str], processes: int = 2, devices: int = 1, fault: str | None = None,
           timeout: float = 600, cwd: str | None = None) -> list[subprocess.CompletedProcess]:
    """Runs ``evojax-rl train --distributed ARGS`` in ``processes`` processes of ``devices`` CPU devices each;
    returns each one's completed process (stdout, stderr, returncode, and ``seconds``: its wall time)."""
    port = free_port()
    began = time.monotonic()
    # (files, not pipes: a process whose pipe fills would block while the other one is being read)
    logs = [(tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")) for _ in range(processes)]
    running = [subprocess.Popen([sys.executable, os.path.join(HERE, "distributed_launch.py"), "train",
                                 "--distributed", *args],
                                env=environment(index, processes, port, devices, fault), cwd=cwd,
                                stdout=out, stderr=err, text=True)
               for index, (out, err) in enumerate(logs)]
    ended: dict[int, float] = {}
    try:
        while len(ended) < processes:
            if time.monotonic() - began > timeout:
                raise subprocess.TimeoutExpired(running[0].args, timeout)
            for index, process in enumerate(running):
                if index not in ended and process.poll() is not None:
                    ended[index] = time.monotonic() - began
            time.sleep(0.05)
        done = []
        for index, (process, (out, err)) in enumerate(zip(running, logs)):
            out.seek(0), err.seek(0)
            result = subprocess.CompletedProcess(process.args, process.returncode, out.read(), err.read())
            result.seconds = ended[index]      # from the launch to this process's end
            done.append(result)
        return done
    finally:
        for process in running:
            if process.poll() is None:
                process.kill()
                process.wait()
        for out, err in logs:
            out.close(), err.close()


def install_fault(spec: str) -> None:
    """Wraps ``runner._Clock.chunk_status`` (every process calls it after each chunk) with the fault."""
    from evojax_rl import runner

    kind, process, generation = spec.split(":")
    if int(os.environ["JAX_PROCESS_ID"]) != int(process):
        return
    real = runner._Clock.chunk_status

    def chunk_status(self, report, seconds):
        status = real(self, report, seconds)
        if report["generation"] >= int(generation):
            if kind == "signal":
                signal.raise_signal(signal.SIGTERM)
            else:
                os.kill(os.getpid(), signal.SIGKILL)
        return status

    runner._Clock.chunk_status = chunk_status


if __name__ == "__main__":
    if os.environ.get(FAULT):
        install_fault(os.environ[FAULT])
    from evojax_rl.cli import main

    sys.exit(main(sys.argv[1:]))
