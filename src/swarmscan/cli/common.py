"""Shared CLI helpers: a parser whose errors are one line, exit 2; number parsing; logging set-up."""

from __future__ import annotations

import argparse
import logging
import sys

from swarmscan.errors import ConfigError


class OneLineErrorParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr and exit code 2 (the project's rule)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        sys.stderr.write(f"swarmscan {self.prog.split(' ', 1)[-1]}: error: {message} (see --help)\n")
        raise SystemExit(2)


def parse_triple(text: str, name: str = "value", positive: bool = True) -> tuple[float, float, float]:
    """Parse ``100x50x30`` or ``100,50,30`` into three floats."""
    sep = "x" if "x" in text.lower() else ","
    parts = text.lower().split(sep)
    if len(parts) != 3:
        raise ConfigError(f"{name} '{text}' must be three numbers like 100x50x30")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise ConfigError(f"{name} '{text}' must be three numbers like 100x50x30") from None
    if positive and any(not (v > 0) or v != v or v == float("inf") for v in vals):
        raise ConfigError(f"{name} '{text}': every size must be a positive finite number of metres")
    return vals  # type: ignore[return-value]


def parse_vector(text: str, name: str = "value", n: int = 3) -> tuple[float, ...]:
    """Parse ``x,y,z`` into ``n`` finite floats."""
    parts = text.split(",")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise ConfigError(f"{name} '{text}' must be {n} comma-separated numbers") from None
    if len(vals) != n or any(v != v or abs(v) == float("inf") for v in vals):
        raise ConfigError(f"{name} '{text}' must be {n} comma-separated finite numbers")
    return vals


def setup_logging(verbosity: int) -> None:
    level = logging.WARNING - 10 * verbosity
    try:
        from rich.logging import RichHandler

        handler: logging.Handler = RichHandler(show_path=False, rich_tracebacks=False)
        fmt = "%(message)s"
    except ImportError:  # pragma: no cover - rich is a core dependency
        handler = logging.StreamHandler()
        fmt = "%(levelname)s %(name)s: %(message)s"
    logging.basicConfig(level=max(level, logging.DEBUG), format=fmt, handlers=[handler], force=True)
