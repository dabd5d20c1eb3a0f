"""Logging: one logger per module under ``robosuite_peg``; robosuite's import-time notices held back.

The project logs through :mod:`logging` (``log = logging.getLogger(__name__)`` in each module). A
library user configures it as any library's (``logging.basicConfig(level=logging.INFO)``); the
``robosuite-peg`` command does it with :func:`configure` (``--log-level``, ``--verbose``).

``import robosuite`` logs five WARNING lines to the console in every process: no private macro file,
no ``robosuite_models`` package, no mink whole-body IK. None of them concerns this task (UR5e, our own
controller, robosuite's default macros), so ``import robosuite_peg`` holds exactly those records back
while it imports robosuite, and only those: every other robosuite message, and these if robosuite was
imported before us, reach the console as usual. To undo it:

* set ``ROBOSUITE_PEG_ROBOSUITE_NOTICES=1`` before the import (nothing is held), or
* call :func:`replay_robosuite_notices` after it (prints the held ones through robosuite's logger),
  which is what ``robosuite-peg --verbose`` does.

The command line also raises robosuite's console threshold from INFO to WARNING (its per-env
"Loading controller configuration" lines), in its own process and, through
:data:`ROBOSUITE_LEVEL_ENV`, in the worker processes it starts; ``--verbose`` lowers it to DEBUG.
A library user's robosuite logger is left as robosuite sets it.
"""

from __future__ import annotations

import logging
import os
import sys

ROBOSUITE_LOGGER = "robosuite_logs"
"""Name of robosuite's logger (``robosuite.utils.log_utils.ROBOSUITE_DEFAULT_LOGGER``)."""
SHOW_NOTICES_ENV = "ROBOSUITE_PEG_ROBOSUITE_NOTICES"
"""Set to ``1`` to let robosuite's import-time notices through."""
IMPORT_NOTICES = (
    "No private macro file found",                # robosuite/macros.py
    "It is recommended to use a private macro file",
    "To setup, run: python",
    "Could not import robosuite_models",          # robosuite/__init__.py
    "Could not load the mink-based whole-body IK",
)
"""Prefixes of the robosuite messages :func:`hold_robosuite_notices` holds back (and no others)."""
ROBOSUITE_LEVEL_ENV = "ROBOSUITE_PEG_ROBOSUITE_LEVEL"
"""A level name; when set (the command line sets it), robosuite's logger gets it at ``import robosuite_peg``."""
LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")

_held: list[logging.LogRecord] = []


class _NoticeFilter(logging.Filter):
    """Drops (and keeps a copy of) the records of :data:`IMPORT_NOTICES`."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.getMessage().startswith(IMPORT_NOTICES):
            _held.append(record)
            return False
        return True


class hold_robosuite_notices:
    """Context manager around ``import robosuite``: holds back its import-time notices.

    The filter sits on robosuite's logger only while the block runs (a logger filter, not a level:
    robosuite sets its logger's level itself when it creates it). Does nothing when robosuite is
    already imported or :data:`SHOW_NOTICES_ENV` is ``1``.
    """

    def __enter__(self) -> hold_robosuite_notices:
        self._filter = None
        if os.environ.get(SHOW_NOTICES_ENV) != "1" and "robosuite" not in sys.modules:
            self._filter = _NoticeFilter()
            logging.getLogger(ROBOSUITE_LOGGER).addFilter(self._filter)
        return self

    def __exit__(self, *exc) -> None:
        if self._filter is not None:
            logging.getLogger(ROBOSUITE_LOGGER).removeFilter(self._filter)
        _apply_robosuite_level()


def _apply_robosuite_level() -> None:
    """robosuite's logger level from :data:`ROBOSUITE_LEVEL_ENV`, if set (by the command line)."""
    name = os.environ.get(ROBOSUITE_LEVEL_ENV, "").upper()
    if name in LOG_LEVELS:
        logging.getLogger(ROBOSUITE_LOGGER).setLevel(name)


def held_robosuite_notices() -> list[str]:
    """The messages held back so far (in this process)."""
    return [r.getMessage() for r in _held]


def replay_robosuite_notices() -> int:
    """Emit the held notices through robosuite's logger (its own console format); returns how many."""
    logger = logging.getLogger(ROBOSUITE_LOGGER)
    records = list(_held)
    _held.clear()
    for record in records:
        logger.handle(record)
    return len(records)


class _TqdmHandler(logging.StreamHandler):
    """A stderr handler that writes through ``tqdm.write`` so log lines do not break progress bars."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            from tqdm import tqdm

            tqdm.write(self.format(record), file=self.stream)
        except Exception:  # noqa: BLE001  (logging must never raise; the handler's own fallback)
            self.handleError(record)


def configure(level: str | int = "INFO", verbose: bool = False) -> logging.Logger:
    """Set up the ``robosuite_peg`` loggers for the command line (idempotent).

    Args:
        level: threshold of the project's log lines (``DEBUG``, ``INFO``, ``WARNING``, ``ERROR``).
        verbose: also ``DEBUG`` lines and robosuite's held import-time notices.
    """
    logger = logging.getLogger("robosuite_peg")
    if isinstance(level, str):
        if level.upper() not in LOG_LEVELS:
            raise ValueError(f"log level {level!r}; valid levels are {', '.join(LOG_LEVELS)}")
        level = getattr(logging, level.upper())
    # robosuite: WARNING and above on the console (DEBUG with --verbose), here and in our worker processes.
    os.environ[ROBOSUITE_LEVEL_ENV] = "DEBUG" if verbose else "WARNING"
    _apply_robosuite_level()
    if verbose:
        level = logging.DEBUG
        replay_robosuite_notices()
    for h in [h for h in logger.handlers if isinstance(h, _TqdmHandler)]:
        logger.removeHandler(h)
    handler = _TqdmHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%H:%M:%S"))
    logger.addHandler(handler)
    logger.setLevel(level)
    return logger


class cli_logging:
    """:func:`configure` for the length of one command, then everything as it was (the handler, the
    levels, :data:`ROBOSUITE_LEVEL_ENV`): ``robosuite_peg.cli.main`` called in-process (tests, notebooks)
    leaves no handler behind."""

    def __init__(self, level: str | int = "INFO", verbose: bool = False):
        self.level, self.verbose = level, verbose

    def __enter__(self) -> logging.Logger:
        self._env = os.environ.get(ROBOSUITE_LEVEL_ENV)
        self._levels = {name: logging.getLogger(name).level for name in ("robosuite_peg", ROBOSUITE_LOGGER)}
        return configure(self.level, self.verbose)

    def __exit__(self, *exc) -> None:
        logger = logging.getLogger("robosuite_peg")
        for h in [h for h in logger.handlers if isinstance(h, _TqdmHandler)]:
            logger.removeHandler(h)
        for name, level in self._levels.items():
            logging.getLogger(name).setLevel(level)
        if self._env is None:
            os.environ.pop(ROBOSUITE_LEVEL_ENV, None)
        else:
            os.environ[ROBOSUITE_LEVEL_ENV] = self._env
