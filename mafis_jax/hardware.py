"""Naming the machine a number was measured on (every results JSON records it)."""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path

import jax

__all__ = ["device_name", "cpu_model", "nvidia_smi_list"]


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
