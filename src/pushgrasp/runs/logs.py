"""Per-iteration logs: a CSV file (flushed per row, truncatable to a checkpoint) and TensorBoard scalars,
and the one reader of them (:func:`read_csv_table`, :func:`read_csv_rows`: gzipped or not, a torn last line
dropped) that the plots, VPG's session layout, exporting and the benchmarks share.

CSV values are written exactly (``repr`` of floats), so two runs that compute the same numbers write the
same bytes; missing values (no loss before learning starts) are empty cells.
"""

from __future__ import annotations

import csv
import gzip
import io
import math
import os
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from pushgrasp.io import atomic_write_text

__all__ = [
    "CSV_COLUMNS",
    "TIMING_COLUMNS",
    "CsvLog",
    "TensorBoardLog",
    "read_csv_rows",
    "read_csv_table",
    "truncate_csv",
]

CSV_COLUMNS: tuple[str, ...] = (
    "iteration",  # 0-based index of this iteration (one environment step)
    "episode",  # 0-based episode index
    "episode_step",  # action index within the episode
    "primitive",  # push | grasp
    "rotation",
    "row",
    "col",
    "explored",  # 1 if the action was an ε-random one
    "reward",
    "grasp_success",  # 0/1
    "push_changed_scene",  # 0/1
    "objects_left",
    "pushed_out",  # objects this action took out of the workspace (lost: not grasped)
    "terminated",  # 0/1: table empty (objects grasped or pushed out of the workspace)
    "truncated",  # 0/1: action budget spent
    "sim_fault",  # empty, or the simulator's fault description
    "epsilon",
    "eta",
    "policy_entropy",
    "max_q",
    "action_q",  # Q of the executed action when it was chosen
    "episode_value_error",  # at an episode's last step: mean over its steps of action_q − achieved return
    "loss",  # mean over this iteration's gradient steps; empty before learning starts
    "mean_q",
    "target_q",
    "grad_norm",
    "td_abs",  # mean |TD error| of the sampled batch(es)
    "beta",  # importance-sampling exponent used by the replay
    "lr",  # learning rate of the iteration's gradient steps (agent.lr_end decays it over the run)
    "clamped",  # bootstrapped V(s′) outside the return range the reward and γ allow (clamped into it)
    "replay_size",
    "gradient_steps",  # cumulative
    "seconds",  # wall seconds of this iteration (episode start + decision + primitive + heightmap + learning)
    "act_seconds",  # of which the decision (all rotations' Q-maps + sampling)
    "env_seconds",  # of which the primitive and the new heightmap (and, at an episode's start, the reset)
    "learn_seconds",  # of which the gradient steps (sampling, targets, update, priorities)
    "sim_seconds",  # simulated seconds of the primitive
    "wall_time",  # Unix time the row was logged: steps per second over any stretch, serial or on Ray
)
TIMING_COLUMNS = ("seconds", "act_seconds", "env_seconds", "learn_seconds", "wall_time")
"""Columns that depend on the wall clock, hence differ between otherwise identical runs."""


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    if hasattr(value, "item"):  # numpy / torch scalars
        return _cell(value.item())
    return str(value)


def _complete_text(path: Path, errors: str = "strict") -> str:
    """A log's text (``.gz``: decompressed) up to its last complete line: a kill mid-write tears the last.
    ``errors="strict"``: ``ValueError`` naming the file for bytes that are not UTF-8."""
    try:
        if path.name.endswith(".gz"):
            with gzip.open(path, "rt", encoding="utf-8", errors=errors) as handle:
                text = handle.read()
        else:
            text = path.read_text(encoding="utf-8", errors=errors)
    except UnicodeDecodeError as error:
        raise ValueError(
            f"log {str(path)!r} is not UTF-8 text ({error}): not a log this package wrote"
        ) from None
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    return text


def read_csv_table(path: str | os.PathLike[str]) -> list[list[str]]:
    """Every complete line of a CSV log (``.gz`` or not) as a list of cells, the header first; bytes that are
    not UTF-8 read as replacement characters (a plot of another tool's log still draws)."""
    return list(csv.reader(io.StringIO(_complete_text(Path(path), errors="replace"))))


def read_csv_rows(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    """All complete data rows of a log (``.gz`` or not) as dicts by its header; ``[]`` if there is no file;
    ``ValueError`` naming the file if it is not UTF-8 text (a resume must not rewrite what it cannot read)."""
    path = Path(path)
    if not path.exists():
        return []
    return list(csv.DictReader(io.StringIO(_complete_text(path))))


def truncate_csv(path: str | os.PathLike[str], rows: int, columns: Iterable[str] = CSV_COLUMNS) -> int:
    """Keep the header and the first ``rows`` data rows of ``path`` (atomically, the header as ``columns``:
    a log from before a column was added gains it, empty in the old rows); returns the rows kept.

    Fewer rows on disk than ``rows`` (a log lost with the machine) is kept as it is and reported on stderr.
    """
    path = Path(path)
    columns = list(columns)
    kept = read_csv_rows(path)
    # A log written before a column was added (its header: ours without the columns added since, in our
    # order) keeps its rows, the new column empty in them; any other header is another file.
    if kept and list(kept[0]) != [c for c in columns if c in kept[0]]:
        raise ValueError(f"{str(path)!r} has columns {list(kept[0].keys())}, expected {columns}")
    if len(kept) < rows:
        print(
            f"pushgrasp: {path} holds {len(kept)} rows, fewer than the checkpoint's {rows}",
            file=sys.stderr,
        )
    kept = kept[:rows]
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(kept)
    atomic_write_text(path, text.getvalue())
    return len(kept)


class CsvLog:
    """Append-only CSV with a fixed header; each row is flushed as it is written."""

    def __init__(self, path: str | os.PathLike[str], columns: Iterable[str] = CSV_COLUMNS) -> None:
        self.path = Path(path)
        self.columns = tuple(columns)
        exists = self.path.exists() and self.path.stat().st_size > 0
        self.rows = len(read_csv_rows(self.path)) if exists else 0
        if exists:
            truncate_csv(self.path, self.rows, self.columns)  # drop a torn last line, check the header
        self._handle = open(self.path, "a", newline="")
        self._writer = csv.writer(self._handle, lineterminator="\n")
        if not exists:
            self._writer.writerow(self.columns)
            self._handle.flush()

    def write(self, row: Mapping[str, Any]) -> None:
        """Append one row; keys must be a subset of the columns."""
        unknown = set(row) - set(self.columns)
        if unknown:
            raise ValueError(f"unknown CSV columns {sorted(unknown)}; expected some of {list(self.columns)}")
        self._writer.writerow([_cell(row.get(c)) for c in self.columns])
        self._handle.flush()
        self.rows += 1

    def sync(self) -> None:
        """Force the rows written so far onto disk (done before each checkpoint records the row count)."""
        self._handle.flush()
        os.fsync(self._handle.fileno())

    def close(self) -> None:
        if not self._handle.closed:
            self._handle.flush()
            self._handle.close()


class TensorBoardLog:
    """Scalars for TensorBoard; ``purge_step`` hides events a killed run logged after its last checkpoint."""

    def __init__(self, directory: str | os.PathLike[str], purge_step: int | None = None) -> None:
        from torch.utils.tensorboard import SummaryWriter  # imported lazily: it pulls in tensorboard

        self.directory = Path(directory)
        self._writer = SummaryWriter(log_dir=str(self.directory), purge_step=purge_step, flush_secs=30)

    def scalars(self, values: Mapping[str, Any], step: int, prefix: str = "") -> None:
        """Log every finite numeric value of ``values`` under ``prefix/name``."""
        for name, value in values.items():
            if isinstance(value, bool):
                value = int(value)
            if hasattr(value, "item"):
                value = value.item()
            if isinstance(value, int | float) and math.isfinite(value):
                self._writer.add_scalar(f"{prefix}{name}", value, global_step=step)

    def flush(self) -> None:
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()
