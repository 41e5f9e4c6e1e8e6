"""The descriptor index: motif descriptors of segments and clips in faiss (L2),
for "which clips move like this one". Ids are catalogue ids (segment or clip)."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..errors import StoreError
from ..versions import check_version, current
from .pose import write_index

FORMAT = "bmsdb-descriptor-index"
FORMAT_VERSION = current("bmsdb-descriptors")


class DescriptorIndex:
    """Exact L2 search over fixed-length descriptors, one faiss file per kind."""

    def __init__(self, folder, kind: str, dim: int, index=None):
        import faiss
        self.folder = Path(folder)
        self.kind = kind
        self.dim = dim
        self.index = index if index is not None else faiss.IndexIDMap2(faiss.IndexFlatL2(dim))

    @property
    def path(self) -> Path:
        return self.folder / f"descriptors-{self.kind}.faiss"

    @property
    def ntotal(self) -> int:
        return int(self.index.ntotal)

    def add(self, ids, vectors) -> None:
        vectors = np.ascontiguousarray(np.asarray(vectors, dtype=np.float32).reshape(-1, self.dim))
        if len(vectors):
            self.index.add_with_ids(vectors, np.asarray(ids, dtype=np.int64))

    def remove(self, ids) -> int:
        import faiss
        ids = np.asarray(list(ids), dtype=np.int64)
        if ids.size == 0:
            return 0
        return int(self.index.remove_ids(faiss.IDSelectorBatch(ids)))

    def ids(self) -> np.ndarray:
        import faiss
        return faiss.vector_to_array(self.index.id_map).astype(np.int64)

    def vector(self, id_: int) -> np.ndarray:
        return self.index.reconstruct(int(id_))

    def search(self, vector, k: int):
        """(squared L2 distances (k,), ids (k,)) nearest first; −1 pads."""
        k = max(1, min(k, max(1, self.ntotal)))
        d, i = self.index.search(np.asarray(vector, dtype=np.float32).reshape(1, self.dim), k)
        return d[0], i[0]

    def save(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + f".tmp-{os.getpid()}")
        meta = self.folder / f"descriptors-{self.kind}.json"
        meta_tmp = meta.with_name(meta.name + f".tmp-{os.getpid()}")
        try:
            write_index(self.index, tmp)
            # the metadata too under a temporary name: a crash must not leave it empty
            meta_tmp.write_text(json.dumps({"format": FORMAT, "format_version": FORMAT_VERSION,
                                            "kind": self.kind, "dim": self.dim,
                                            "ntotal": self.ntotal}))
            os.replace(tmp, self.path)
            os.replace(meta_tmp, meta)
        except (OSError, RuntimeError) as exc:  # faiss reports a failed write as RuntimeError
            tmp.unlink(missing_ok=True)
            meta_tmp.unlink(missing_ok=True)
            raise StoreError(f"cannot write the descriptor index: "
                             f"{getattr(exc, 'strerror', None) or exc}", file=str(self.path)) from None

    @classmethod
    def open(cls, folder, kind: str, dim: int) -> "DescriptorIndex":
        import faiss
        folder = Path(folder)
        meta_path = folder / f"descriptors-{kind}.json"
        if not meta_path.exists():
            return cls(folder, kind, dim)
        try:
            meta = json.loads(meta_path.read_text())
            if not isinstance(meta, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as exc:
            raise StoreError(f"unreadable descriptor index metadata: {exc}",
                             file=str(meta_path)) from None
        check_version("bmsdb-descriptors", meta.get("format_version"), str(meta_path))
        if int(meta.get("dim", dim)) != dim:
            return cls(folder, kind, dim)  # descriptors changed shape: start again
        try:
            return cls(folder, kind, dim, faiss.read_index(str(folder / f"descriptors-{kind}.faiss")))
        except (RuntimeError, OSError) as exc:
            raise StoreError(f"unreadable descriptor index: {exc}", file=str(meta_path)) from None
