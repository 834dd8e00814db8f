"""User files: reading with one clear error, and writing atomically (never half-written)."""

from __future__ import annotations

import contextlib
import os
import tempfile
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


def read_toml(path: str | Path, what: str, error: type[DamperCasadiError]) -> dict:
    """A TOML file's tables; ``error`` naming ``what`` and the path when it is missing,
    unreadable or not TOML."""
    import tomllib

    try:
        return tomllib.loads(read_text(path, what, error))
    except tomllib.TOMLDecodeError as e:
        raise error(f"{what} '{path}' is not valid TOML: {e}") from None


def read_json(path: str | Path, what: str, error: type[DamperCasadiError]):
    """A JSON file's value; ``error`` naming ``what`` and the path when it is missing,
    unreadable or not JSON."""
    import json

    try:
        return json.loads(read_text(path, what, error))
    except json.JSONDecodeError as e:
        raise error(f"{what} '{path}' is not JSON: {e}") from None


def finite_number(text, where: str, error: type[DamperCasadiError]) -> float:
    """``float(text)``, finite; else ``error`` with ``where`` (naming the file, line or column)."""
    import math

    try:
        v = float(text)
    except (TypeError, ValueError):
        raise error(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise error(f"{where}: value is {text} (not finite)")
    return v


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_output(path: str | Path, what: str, error: type[DamperCasadiError]):
    """Yield a temporary path beside ``path`` (same suffix); on success it replaces ``path``,
    on any failure it is removed, so ``path`` is never left half-written."""
    path = Path(path)
    if path.is_dir():
        raise error(f"{what} '{path}' is a directory")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise error(f"{what} folder '{parent}' does not exist")
    if path.exists() and not path.is_file():
        raise error(f"{what} '{path}' exists and is not a regular file (a device or a socket?); "
                    "give a file path")
    if not parent.is_dir():
        raise error(f"{what} '{path}': '{parent}' is not a folder")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=parent)
    except OSError as e:
        raise error(f"cannot write {what} '{path}': {e.strerror or e}") from None
    os.close(fd)
    try:
        try:
            yield Path(tmp)
            os.chmod(tmp, 0o666 & ~_umask())  # as any other tool's output (mkstemp makes it 0600)
            os.replace(tmp, path)
        except OSError as e:  # a full disk, a folder that went read-only
            raise error(f"cannot write {what} '{path}': {e.strerror or e}; nothing was written") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def place_staged(staged: Path, out: Path, what: str, error: type[DamperCasadiError]) -> None:
    """Move the files of a finished staging folder into ``out`` (the folder itself becomes
    ``out`` when that does not exist yet). Every obstacle (a directory or device where a file
    goes) is found before anything is replaced, so ``out`` gets all the files or none."""
    staged, out = Path(staged), Path(out)
    if not out.exists():
        os.replace(staged, out)
        return
    files = sorted(staged.iterdir())
    blocked = [out / f.name for f in files if (out / f.name).exists() and not (out / f.name).is_file()]
    if blocked:
        one = len(blocked) == 1
        raise error(f"cannot write {what} into '{out}': {', '.join(str(b) for b in blocked)} "
                    f"{'is not a regular file' if one else 'are not regular files'} (the {what} writes "
                    f"{', '.join(f.name for f in files)}); remove {'it' if one else 'them'} or write elsewhere")
    for f in files:
        os.replace(f, out / f.name)


def finite_json(obj):
    """NaN and infinities as null (JSON has no NaN: a script's parser would choke on it)."""
    import math

    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_json(v) for v in obj]
    if hasattr(obj, "tolist"):  # numpy arrays and scalars
        return finite_json(obj.tolist())
    return obj


def check_keys(got, allowed, where: str, error: type[DamperCasadiError], what: str = "key(s)",
               note: str = "") -> None:
    """Refuse the keys of a file's table that are not ``allowed``: one schema check for every
    reader, its message ``"<where> has unknown <what> a, b; allowed: <allowed><note>"`` (the
    allowed names in the order given).

    Parameters
    ----------
    got : iterable of str
        The table's keys.
    allowed : iterable of str
        The keys it may have.
    where : str
        The file and table (``"problem file 'p.toml': [lap]"``).
    error : type
        The DamperCasadiError subclass to raise.
    what : str
        What a key is called in the message (``"key(s)"``, ``"table(s)"``).
    note : str
        Appended to the allowed list (``" (the start value)"``)."""
    allowed = list(allowed)
    bad = sorted(set(got) - set(allowed))
    if bad:
        raise error(f"{where} has unknown {what} {', '.join(map(str, bad))}; allowed: {', '.join(allowed)}{note}")
