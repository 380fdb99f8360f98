"""FMU files shipped to dask workers by content, so that no task depends on the client's disk.

A worker on another machine cannot open the client's ``build/fmus``. :class:`FmuBundle` holds the FMU
files themselves, named by the SHA-256 of their names and bytes. :class:`ShipFmus`, a dask worker plugin,
carries it to every worker, also to one that joins or restarts later, and writes the files there once per
content (:meth:`FmuBundle.directory`), into a cache of the user's own that later tasks and sweeps find by
that hash; a task takes only the :class:`ShippedFmus` reference.

The cache is ``$TMPDIR/mwip-cosim-fmus-<uid>/<sha256>/``: the user's own folder (mode 0700, checked to be
a real directory owned by the user, not a link), and the files in it are checked against their digest once
per process before they are used, so nobody else on the machine can slip other FMUs in.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from mwip_cosim.master import CosimError

try:  # the sweep extra; without it the plugin is never registered
    from distributed import WorkerPlugin as _WorkerPlugin
except ImportError:  # pragma: no cover - the [sweep] extra is missing
    _WorkerPlugin = object

#: The cache of shipped FMUs on a machine, under the temporary directory, one per user: a folder per content hash.
CACHE_DIR = "mwip-cosim-fmus"

#: The cached folders this process has checked against their digest (digest to folder).
_CHECKED: dict[str, Path] = {}


def cache_root() -> Path:
    """The user's own cache of shipped FMUs: ``$TMPDIR/mwip-cosim-fmus-<uid>``, created 0700, checked.

    Returns
    -------
    pathlib.Path
        The folder.

    Raises
    ------
    CosimError
        If the path is a link, or a folder that another user owns or others may write to.
    """
    uid = os.getuid() if hasattr(os, "getuid") else 0
    root = Path(tempfile.gettempdir()) / f"{CACHE_DIR}-{uid}"
    try:
        root.mkdir(mode=0o700)
    except FileExistsError:
        pass
    info = root.lstat()
    if stat.S_ISLNK(info.st_mode) or not stat.S_ISDIR(info.st_mode):
        raise CosimError(f"{root} is not a folder of its own (a link or a file): the shipped FMUs are not put there")
    if hasattr(os, "getuid") and (info.st_uid != uid or info.st_mode & 0o022):
        raise CosimError(
            f"{root} belongs to another user or others may write to it: the shipped FMUs are not put there"
        )
    return root


@dataclass(frozen=True)
class FmuBundle:
    """FMU files by content: what a dask task needs instead of a path on the client.

    Attributes
    ----------
    digest : str
        SHA-256 (hex) of the file names and contents, in name order.
    files : tuple of (str, bytes)
        File name and content of each FMU.
    """

    digest: str
    files: tuple[tuple[str, bytes], ...]

    @classmethod
    def from_directory(cls, fmus_dir: str | Path, names: Iterable[str]) -> FmuBundle:
        """The named FMU files of a directory.

        Parameters
        ----------
        fmus_dir : str or pathlib.Path
            Directory of the built FMUs.
        names : iterable of str
            File names, e.g. ``MwipPlant.fmu``.

        Returns
        -------
        FmuBundle
            The files and their digest.

        Raises
        ------
        CosimError
            If a file is missing.
        """
        files = []
        for name in sorted(set(names)):
            path = Path(fmus_dir) / name
            if not path.is_file():
                raise CosimError(f"{path} not found; build the FMUs first: mwip-cosim build --out {fmus_dir}")
            files.append((name, path.read_bytes()))
        return cls(_digest(files), tuple(files))

    def directory(self, root: str | Path | None = None) -> Path:
        """The files on this machine: written once per content hash, found again by later calls.

        Parameters
        ----------
        root : str or pathlib.Path, optional
            Where the cache lives; default :func:`cache_root`.

        Returns
        -------
        pathlib.Path
            A directory holding exactly the bundle's files.

        Raises
        ------
        CosimError
            If the files do not match their digest, in the bundle or on disk.
        """
        if _digest(self.files) != self.digest:
            raise CosimError(f"the shipped FMUs do not match their digest {self.digest[:12]}")
        root = Path(root) if root is not None else cache_root()
        final = root / self.digest
        if final.is_dir():
            return checked_directory(final, self.digest)
        root.mkdir(parents=True, exist_ok=True)
        # Written beside, then renamed: a task that finds the folder finds it whole, and two tasks that write
        # it at once both end with the same content.
        partial = Path(tempfile.mkdtemp(prefix=f".{self.digest[:12]}-", dir=root))
        try:
            for name, data in self.files:
                (partial / name).write_bytes(data)
            os.replace(partial, final)
        except OSError:
            if not final.is_dir():
                raise
        finally:
            shutil.rmtree(partial, ignore_errors=True)
        return checked_directory(final, self.digest)


def checked_directory(folder: Path, digest: str) -> Path:
    """``folder`` once its files are checked to be the ones of ``digest`` (once per process and folder).

    Parameters
    ----------
    folder : pathlib.Path
        A cached folder.
    digest : str
        The content hash it must hold.

    Returns
    -------
    pathlib.Path
        The folder.

    Raises
    ------
    CosimError
        If its files are not those (changed, removed or added by anyone after they were written).
    """
    if _CHECKED.get(digest) == folder:
        return folder
    files = sorted((p.name, p.read_bytes()) for p in folder.iterdir() if p.is_file())
    if _digest(files) != digest:
        raise CosimError(f"{folder} does not hold the FMUs of digest {digest[:12]}: remove it and run again")
    _CHECKED[digest] = folder
    return folder


@dataclass(frozen=True)
class ShippedFmus:
    """What a task takes instead of a path: the digest of FMUs that :class:`ShipFmus` put on its machine.

    Attributes
    ----------
    digest : str
        The bundle's content hash.
    """

    digest: str

    def directory(self) -> Path:
        """The folder of the FMUs on this machine.

        Returns
        -------
        pathlib.Path
            The checked folder.

        Raises
        ------
        CosimError
            If they were not shipped to this machine, or were changed since.
        """
        folder = cache_root() / self.digest
        if not folder.is_dir():
            raise CosimError(f"the FMUs {self.digest[:12]} were not shipped to this worker")
        return checked_directory(folder, self.digest)


class ShipFmus(_WorkerPlugin):
    """A dask worker plugin: the bundle's files on every worker's machine, also on workers that join later.

    Parameters
    ----------
    bundle : FmuBundle
        The files.
    version : str
        The client's mwip-cosim version: a worker that runs another refuses to start the plugin.
    """

    def __init__(self, bundle: FmuBundle, version: str) -> None:
        self.bundle = bundle
        self.version = version
        self.name = f"mwip-cosim-fmus-{bundle.digest[:16]}"

    def setup(self, worker=None) -> None:  # noqa: ARG002 - the WorkerPlugin signature
        """Check the worker's mwip-cosim version, then write the files (dask calls it on each worker)."""
        from importlib.metadata import version

        theirs = version("mwip-cosim")
        if theirs != self.version:
            raise CosimError(f"this worker runs mwip-cosim {theirs}, the client {self.version}")
        self.bundle.directory()


def _digest(files: Iterable[tuple[str, bytes]]) -> str:
    digest = hashlib.sha256()
    for name, data in files:
        digest.update(name.encode())
        digest.update(b"\0")
        digest.update(hashlib.sha256(data).digest())
    return digest.hexdigest()


__all__ = ["CACHE_DIR", "FmuBundle", "ShipFmus", "ShippedFmus", "cache_root", "checked_directory"]
