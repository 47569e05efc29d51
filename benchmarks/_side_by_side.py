"""Benchmark helpers: run child processes side by side, one pinned single-device process per
core (as ``fasjax sweep`` runs its workers on a CPU host), and start their timed runs
together."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import time

from fasjax.sweep.workers import pin_process, schedulable_cpus


def per_core_env() -> dict[str, str]:
    """The environment of a per-core child: one JAX CPU device, one intra-op thread."""
    return dict(os.environ, JAX_NUM_CPU_DEVICES="1", PJRT_NPROC="1")


def pin(index: int) -> None:
    """Pin this process to the ``index``-th schedulable CPU (cyclically)."""
    cpus = schedulable_cpus()
    pin_process(cpus[index % len(cpus)])


def barrier(folder: str | os.PathLike, tag: str, index: int, count: int) -> None:
    """Wait until all ``count`` processes have reached the barrier ``tag`` in ``folder``."""
    pathlib.Path(folder, f"{tag}-{index}").touch()
    while len(list(pathlib.Path(folder).glob(f"{tag}-*"))) < count:
        time.sleep(0.005)


def run_children(commands: list[list[str]], env: dict[str, str], what: str) -> list[dict]:
    """Start every command at once; return the JSON object each printed last. Exits with the
    child's error output if one fails."""
    procs = [subprocess.Popen([sys.executable, *cmd], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for cmd in commands]
    outs = []
    for p in procs:
        stdout, stderr = p.communicate()
        if p.returncode != 0:
            sys.exit(f"benchmark child {what} failed:\n{stderr}")
        outs.append(json.loads(stdout.strip().splitlines()[-1]))
    return outs


def machine() -> str:
    """The machine in words: the CPU model and its widest vector ISA (the results files
    carry the number of cores beside it)."""
    import platform

    model, flags = platform.processor() or platform.machine(), set()
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                model = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
    except OSError:
        pass
    isa = ("AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags
           else "AVX" if "avx" in flags else "")
    return model + (f", {isa}" if isa else "")
