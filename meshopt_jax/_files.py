"""Writing files so that none is ever left half-written, and the checked content of a mesh
file (`FileMesh`) that the format writers share. Host.

Every writer writes to a temporary file in the target's own folder and renames it onto
the target when done (`os.replace`, atomic on POSIX and Windows within one file system),
so a failed or interrupted write leaves the old file, or nothing, at the path, never a
partial one. Output made of several files (XDMF with its HDF5 data, the SPECFEM2D set)
is written into a temporary folder beside them and each file is renamed into place.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from typing import NamedTuple

import numpy as np

from ._errors import MeshoptError

__all__ = ["FileMesh", "atomic_path", "atomic_folder", "check_folder"]


class FileMesh(NamedTuple):
    """What a mesh file holds, checked and in the file's axes (see `write_mesh`)."""

    points: np.ndarray  # (n, 2) float64: x and y, y = depth (or -depth with z_up)
    triangles: np.ndarray  # (m, 3) int64, counter-clockwise in the file's (x, y)
    layer: np.ndarray  # (m,) int64, >= 0
    groups: dict[str, np.ndarray]  # name -> (k, 2) int64 edges: the curves, then the boundary groups
    tags: dict[str, int]  # group name -> physical tag (after the layers' 1..n_layers)
    cell_data: dict[str, np.ndarray]  # name -> (m, ...) per triangle: velocity and the extras
    layer_names: dict[int, str] | None = None  # layer -> its group's name; None / absent: layer_k

    def layer_name(self, k: int) -> str:
        """The name of layer ``k``'s group: its entry in ``layer_names`` or ``layer_k``."""
        return (self.layer_names or {}).get(int(k), f"layer_{k}")

    @property
    def n_layers(self) -> int:
        return int(self.layer.max()) + 1 if len(self.layer) else 1


def check_folder(path) -> str:
    """The absolute folder of ``path``; `MeshoptError` naming the path if it does not exist."""
    folder = os.path.dirname(os.path.abspath(os.fspath(path)))
    if not os.path.isdir(folder):
        raise MeshoptError(f"{os.fspath(path)}: the folder {folder} does not exist")
    return folder


def _umask_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextmanager
def atomic_path(path) -> Iterator[str]:
    """A temporary file name in ``path``'s folder (same extension) to write to; renamed
    onto ``path`` when the block ends normally, removed when it raises."""
    path = os.fspath(path)
    folder = check_folder(path)
    stem, ext = os.path.splitext(os.path.basename(path))
    fd, tmp = tempfile.mkstemp(prefix=f".{stem}.", suffix=f".part{ext}", dir=folder)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, _umask_mode())  # mkstemp makes it private; give it a plain file's mode
        os.replace(tmp, path)
    except BaseException:
        with suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextmanager
def atomic_folder(folder) -> Iterator[str]:
    """A temporary folder inside ``folder``: the files written into it are renamed into
    ``folder`` under the same names when the block ends normally (each rename atomic);
    the temporary folder and all in it are removed either way."""
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise MeshoptError(f"the folder {folder} does not exist")
    tmp = tempfile.mkdtemp(prefix=".meshopt-part-", dir=folder)
    try:
        yield tmp
        mode = _umask_mode()
        for name in sorted(os.listdir(tmp)):
            os.chmod(os.path.join(tmp, name), mode)
            os.replace(os.path.join(tmp, name), os.path.join(folder, name))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
