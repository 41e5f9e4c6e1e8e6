"""The faiss indexes of an archive: poses (chordal embeddings of frames) and motif
descriptors. Only this package knows faiss. Every index is a cache: it can be
rebuilt from the store, and it records the catalogue state it was built from."""
from .descriptors import DescriptorIndex
from .pose import (ANALYSIS_FPS, INDEX_JOINTS, INDEX_ROOT, PoseIndex, choose_factory,
                   frame_id, split_id)

__all__ = ["PoseIndex", "DescriptorIndex", "choose_factory", "frame_id", "split_id",
           "ANALYSIS_FPS", "INDEX_JOINTS", "INDEX_ROOT"]
