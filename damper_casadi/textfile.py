"""Reading a user's text file with one clear error when it cannot be read."""

from __future__ import annotations

from pathlib import Path

from damper_casadi.errors import DamperCasadiError


def read_text(path: str | Path, what: str, error: type[DamperCasadiError], encoding: str = "utf-8") -> str:
    """The file's text; ``error`` naming ``what`` and the path when it is missing or unreadable."""
    path = Path(path)
    try:
        return path.read_text(encoding=encoding)
    except FileNotFoundError:
        raise error(f"{what} '{path}' does not exist") from None
    except (IsADirectoryError, UnicodeDecodeError, PermissionError) as e:
        raise error(f"{what} '{path}' cannot be read: {e}") from None
