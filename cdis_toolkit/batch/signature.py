"""Fingerprints of a scene's input files, cheap to check and exact when it matters.

A rerun must skip a finished scene without reading it (a ScanNet scene is gigabytes), yet
never keep an output whose inputs changed. Two digests do both:

- ``stat``: SHA-256 over every file's relative path, size and modification time (ns) —
  one ``stat`` per file, no reading. A match means "unchanged" (the usual rerun).
- ``content``: SHA-256 over every file's relative path, size and bytes. Computed by the
  worker that runs the scene (the files are read anyway). When ``stat`` differs — the
  dataset was copied without keeping times, or touched — the content decides: equal
  content keeps the outputs (the marker is refreshed), other content reruns the scene.

Files are every regular file below the scene folder (links followed) except hidden names
(``.*``: temporaries, editors' files) and the ``masks-<provider>`` caches that ``cdis masks``
writes into a scene, which are outputs, not inputs.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

MASK_CACHE_PREFIX = "masks-"
"""Scene sub-folders that are mask caches (outputs of ``cdis masks``), not inputs."""
CHUNK = 1 << 20
"""Bytes read at a time while hashing content."""

__all__ = ["InputSignature", "content_digest", "input_files", "path_stamp", "stat_signature"]


@dataclass(frozen=True)
class InputSignature:
    """The inputs of one scene: file count, total bytes, and the two digests (hex)."""

    files: int
    bytes: int
    stat: str
    content: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"files": self.files, "bytes": self.bytes, "stat": self.stat,
                "content": self.content}

    @classmethod
    def from_dict(cls, data: Any) -> InputSignature | None:
        """The signature recorded in a marker, or None when it is malformed."""
        if not isinstance(data, dict):
            return None
        files, size, stat, content = (data.get(k) for k in ("files", "bytes", "stat", "content"))
        if not (isinstance(files, int) and isinstance(size, int) and isinstance(stat, str)):
            return None
        return cls(files, size, stat, content if isinstance(content, str) else None)


def input_files(root: Path, exclude: Iterable[Path] = ()) -> Iterator[tuple[str, os.stat_result]]:
    """(relative POSIX path, stat) of the input files below ``root``, sorted by path.

    Folders in ``exclude`` (e.g. an output folder inside the scene) are left out.
    """
    root = Path(root)
    excluded = {os.path.abspath(p) for p in exclude}
    seen: set[tuple[int, int]] = set()
    found: list[tuple[str, os.stat_result]] = []

    def walk(folder: str, prefix: str) -> None:
        info = os.stat(folder)
        if (info.st_dev, info.st_ino) in seen:  # a link loop
            return
        seen.add((info.st_dev, info.st_ino))
        with os.scandir(folder) as entries:
            for entry in entries:
                relative = f"{prefix}{entry.name}"
                if entry.name.startswith(".") or os.path.abspath(entry.path) in excluded:
                    continue
                if entry.is_dir(follow_symlinks=True):
                    if not prefix and entry.name.startswith(MASK_CACHE_PREFIX):
                        continue
                    walk(entry.path, relative + "/")
                elif entry.is_file(follow_symlinks=True):
                    found.append((relative, entry.stat(follow_symlinks=True)))

    walk(str(root), "")
    found.sort(key=lambda item: item[0])
    return iter(found)


def stat_signature(root: Path, exclude: Iterable[Path] = ()) -> InputSignature:
    """The cheap signature of ``root``'s inputs (sizes and times, nothing read)."""
    digest = hashlib.sha256()
    files = size = 0
    for relative, info in input_files(root, exclude):
        digest.update(f"{relative}\0{info.st_size}\0{info.st_mtime_ns}\n".encode())
        files += 1
        size += info.st_size
    return InputSignature(files, size, digest.hexdigest())


def content_digest(root: Path, exclude: Iterable[Path] = ()) -> InputSignature:
    """Both digests of ``root``'s inputs; reads every input file once."""
    by_stat = hashlib.sha256()
    by_content = hashlib.sha256()
    files = size = 0
    buffer = bytearray(CHUNK)
    view = memoryview(buffer)
    for relative, info in input_files(root, exclude):
        by_stat.update(f"{relative}\0{info.st_size}\0{info.st_mtime_ns}\n".encode())
        by_content.update(f"{relative}\0{info.st_size}\0".encode())
        with open(root / relative, "rb", buffering=0) as handle:
            while count := handle.readinto(buffer):
                by_content.update(view[:count])
        files += 1
        size += info.st_size
    return InputSignature(files, size, by_stat.hexdigest(), by_content.hexdigest())


def path_stamp(path: Path) -> str:
    """The stat digest of a file or folder named by a plugin option (model weights, mask
    folders): part of the parameters, so replacing the file reruns the scenes."""
    path = Path(path)
    if path.is_dir():
        return stat_signature(path).stat
    try:
        info = path.stat()
    except OSError:
        return "missing"
    return hashlib.sha256(f"{info.st_size}\0{info.st_mtime_ns}".encode()).hexdigest()
