"""FMU files shipped to dask workers by content, so that no task depends on the client's disk.

A worker on another machine cannot open the client's ``build/fmus``. :class:`FmuBundle` holds the FMU
files themselves, named by the SHA-256 of their names and bytes; the client scatters it to the workers
once (``client.scatter(bundle, broadcast=True)``), every task takes it as an argument, and
:meth:`FmuBundle.directory` writes the files on the worker's machine once per content, into a cache that
later tasks and sweeps find by that hash.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from mwip_cosim.master import CosimError

#: The cache of shipped FMUs on a machine, under the temporary directory: one folder per content hash.
CACHE_DIR = "mwip-cosim-fmus"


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

    def directory(self, cache_root: str | Path | None = None) -> Path:
        """The files on this machine: written once per content hash, found again by later calls.

        Parameters
        ----------
        cache_root : str or pathlib.Path, optional
            Where the cache lives; default :data:`CACHE_DIR` under the temporary directory.

        Returns
        -------
        pathlib.Path
            A directory holding exactly the bundle's files.

        Raises
        ------
        CosimError
            If the files do not match their digest (a corrupted transfer).
        """
        if _digest(self.files) != self.digest:
            raise CosimError(f"the shipped FMUs do not match their digest {self.digest[:12]}")
        root = Path(cache_root) if cache_root is not None else Path(tempfile.gettempdir()) / CACHE_DIR
        final = root / self.digest
        if final.is_dir():
            return final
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
        return final


def _digest(files: Iterable[tuple[str, bytes]]) -> str:
    digest = hashlib.sha256()
    for name, data in files:
        digest.update(name.encode())
        digest.update(b"\0")
        digest.update(hashlib.sha256(data).digest())
    return digest.hexdigest()


__all__ = ["CACHE_DIR", "FmuBundle"]
