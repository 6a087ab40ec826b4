"""The machine a run is on: its name (every results JSON records it) and its free memory."""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path

import jax

__all__ = ["available_memory_bytes", "device_name", "cpu_model", "nvidia_smi_list"]


def nvidia_smi_list() -> str | None:
    """``nvidia-smi -L``'s text (one line per GPU), or None without a working nvidia-smi."""
    try:
        out = subprocess.run(["nvidia-smi", "-L"], capture_output=True, text=True, check=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``, else ``platform.processor()``)."""
    model = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return model


def device_name() -> str:
    """The accelerator as ``nvidia-smi -L`` lists it, else the CPU model and core count."""
    if jax.default_backend() == "gpu":
        return nvidia_smi_list() or jax.devices()[0].device_kind
    return f"{cpu_model()} ({os.cpu_count()} logical cores visible; JAX on CPU)"


def available_memory_bytes(devices=None) -> int | None:
    """Memory a new run's arrays can still take on ``devices`` (default ``jax.devices()``).

    Accelerators: the sum over the devices of the allocator's limit less what is in use
    (``Device.memory_stats``). CPU devices share the host's RAM, so CPU gives
    ``MemAvailable`` of ``/proc/meminfo`` once, however many host devices XLA shows. None
    when the platform reports neither.
    """
    devices = list(jax.devices() if devices is None else devices)
    if all(d.platform == "cpu" for d in devices):
        try:
            for line in Path("/proc/meminfo").read_text().splitlines():
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
        except (OSError, ValueError, IndexError):
            return None
        return None
    total = 0
    for d in devices:
        stats = d.memory_stats() if hasattr(d, "memory_stats") else None
        if not stats or "bytes_limit" not in stats:
            return None
        total += stats["bytes_limit"] - stats.get("bytes_in_use", 0)
    return total
