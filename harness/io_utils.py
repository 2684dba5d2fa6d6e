"""Atomic file writes: a temporary file in the target folder, then os.replace.

A crash, Ctrl-C or a full disk leaves either the old file or the new one,
never a half-written one.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from pathlib import Path

from .errors import UserError


def image_stem(scene: str, envmap: str) -> str:
    """``<scene>__<envmap>``, the start of a point's image file names, with path separators made ``_``.

    Scenes and envmaps may be given as paths (``../maps/sky.exr``): their names keep every other
    character (``studio@128x64``, ``synthetic:sky`` stay as they were), so no image is written
    outside the images folder.
    """
    return f"{_file_safe(scene)}__{_file_safe(envmap)}"


def missing_file(path: Path) -> str:
    """Why ``path`` cannot be read as a file, for a message: "is a folder, not a file" or "does not exist"."""
    return "is a folder, not a file" if path.is_dir() else "does not exist"


def _file_safe(name: str) -> str:
    return str(name).replace("/", "_").replace("\\", "_").replace("\0", "_")


_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_path(path, suffix: str | None = None):
    """Yield a temporary path beside ``path``; on success rename it into place.

    A symbolic link is followed (the file it names is replaced, the link kept). A device, FIFO or
    socket (``-o /dev/null``) is never replaced: the finished temporary file, written elsewhere,
    is copied into it.
    """
    path = Path(path)
    if path.is_symlink():
        path = Path(os.path.realpath(path))
    special = path.exists() and not path.is_file() and not path.is_dir()
    try:
        if not special:
            path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix,
                                   dir=None if special else path.parent)
        os.close(fd)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; results are meant to be shared
    except PermissionError:
        raise UserError(f"no permission to write in {path.parent}; choose another output folder with -o") from None
    except (FileExistsError, NotADirectoryError):
        raise UserError(f"cannot write {path}: a part of {path.parent} is a file, not a folder") from None
    except OSError as error:
        raise UserError(f"cannot write {path}: {error.strerror}") from None
    try:
        yield Path(tmp)
        if special:
            with open(tmp, "rb") as source, open(path, "wb") as target:
                shutil.copyfileobj(source, target)
            os.unlink(tmp)
        else:
            os.replace(tmp, path)
    except OSError as error:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(error, PermissionError):
            raise UserError(f"no permission to write {path}") from None
        raise UserError(f"writing {path} failed ({error.strerror}); the previous file, if any, is intact") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_bytes_atomic(path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def write_text_atomic(path, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path, obj) -> None:
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def read_toml(path, what: str) -> dict:
    """Parse a TOML file; a missing, malformed or non-UTF-8 file is a one-line :class:`UserError`.

    ``what`` names the file's role in the message (e.g. "sweep config").
    """
    import tomllib

    path = Path(path)
    if not path.is_file():
        raise UserError(f"{what} {path} {missing_file(path)}")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8-sig"))  # -sig: a leading BOM is not a statement
    except tomllib.TOMLDecodeError as error:
        raise UserError(f"{path}: malformed TOML: {error}") from None
    except UnicodeDecodeError:
        raise UserError(f"{path}: not a UTF-8 text file") from None


def read_json(path, what: str, fix: str = ""):
    """Parse a JSON file; a missing, malformed or non-UTF-8 file is a one-line :class:`UserError`.

    ``what`` names the file's role in the message, ``fix`` (optional) says what to do.
    """
    path = Path(path)
    tail = f"; {fix}" if fix else ""
    if not path.is_file():
        raise UserError(f"{what} {path} {missing_file(path)}{tail}")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise UserError(f"{what} {path} is not valid JSON ({error}){tail}") from None
