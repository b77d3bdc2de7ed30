"""Where live-tuned values are kept between runs, written atomically, reloaded only when asked.

* A design from the user's own parameter file: the tuned values go into that file, as a ``[tuned]``
  table at its end under a marker line — the rest of the file (comments included) is kept byte for
  byte — and the file is replaced atomically (a temporary file in the same directory, fsync,
  ``os.replace``): a crash leaves the old file or the new one, never a torn one.
* A shipped preset is never written: its tuned values go to a state file of the user's
  (``--tune-state FILE``; default ``$XDG_STATE_HOME/offboard/<preset>.tuned.toml``, i.e.
  ``~/.local/state/offboard/…``).

The file flies as written at the next start; the tuned values are applied only with
``offboard run --resume-params``, which says what differs from the file.
"""

from __future__ import annotations

import math
import os
import tempfile
import tomllib
from collections.abc import Mapping
from pathlib import Path

import tomli_w

from offboard.control.params import ParamSet, is_shipped
from offboard.errors import ConfigurationError

__all__ = ["MARKER", "NOT_PERSISTED", "TuneStore", "atomic_write_text"]

MARKER = "# --- live-tuned values (offboard run): applied only with --resume-params ---"
NOT_PERSISTED = frozenset({"TUNE_HOLD", "REF_ROLL", "REF_PITCH", "REF_YAW", "CTL_RATE_HZ"})


def atomic_write_text(path: Path, text: str) -> None:
    """Replace ``path`` by ``text`` so that a crash leaves either the old or the new file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        if path.exists():
            os.chmod(tmp, path.stat().st_mode & 0o777)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def _state_dir() -> Path:
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "offboard"


class TuneStore:
    """The tuned values of one design: in the user's file, or in a state file for a shipped preset."""

    def __init__(self, pset: ParamSet, state_file: Path | None = None) -> None:
        self.pset = pset
        user_file = pset.path is not None and state_file is None and not is_shipped(pset.path)
        self.path: Path = pset.path if user_file and pset.path is not None else (
            state_file or _state_dir() / f"{pset.name}.tuned.toml"
        )
        self.in_param_file = user_file
        self.writes = 0

    def load(self) -> dict[str, float]:
        """The tuned values stored (empty if none); a state file must belong to this design."""
        if not self.path.exists():
            return {}
        try:
            raw = tomllib.loads(self.path.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ConfigurationError(f"{self.path}: not a readable tuned-values file ({exc})") from None
        if not self.in_param_file and raw.get("design") not in (None, self.pset.name):
            raise ConfigurationError(
                f"{self.path} holds tuned values of design {raw.get('design')!r}, not {self.pset.name!r}"
            )
        tuned = raw.get("tuned", {})
        out: dict[str, float] = {}
        for k, v in tuned.items():
            if k == "rate_hz":
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigurationError(f"{self.path}: tuned.{k} = {v!r} is not a finite number")
            out[str(k)] = float(v)
        return out

    def rate_hz(self) -> float | None:
        if not self.path.exists():
            return None
        raw = tomllib.loads(self.path.read_text(encoding="utf-8"))
        r = raw.get("tuned", {}).get("rate_hz")
        return float(r) if isinstance(r, int | float) else None

    def save(self, tuned: Mapping[str, float], rate_hz: float) -> None:
        """Write the tuned values (those that differ from the file's design), atomically."""
        table = {"tuned": {"rate_hz": round(rate_hz, 3), **{k: float(v) for k, v in sorted(tuned.items())}}}
        if self.in_param_file:
            text = self.path.read_text(encoding="utf-8")
            head = text.split("\n" + MARKER, 1)[0].split(MARKER, 1)[0].rstrip("\n")
            new = f"{head}\n\n{MARKER}\n{tomli_w.dumps(table)}"
        else:
            new = (
                f"# live-tuned values of the shipped design {self.pset.name!r} (offboard run)\n"
                f"{tomli_w.dumps({'design': self.pset.name, **table})}"
            )
        atomic_write_text(self.path, new)
        self.writes += 1
