"""Arrow columns to ServoLog signals without a copy (shared by the Parquet and CSV readers).

A float64 column of one chunk without nulls becomes a read-only numpy view of the Arrow
buffer itself, sealed with :func:`dbbkit.log.model.seal_array` (numpy can never make it
writeable, and the reader drops the table, so nothing else holds the buffer). Other
columns (several chunks, integer or float32 values) cost one conversion copy.

``numpy.frombuffer`` on the buffer is used instead of ``Array.to_numpy``, which imports
pandas (about 0.35 s per process) on first use.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from dbbkit.log.model import seal_array


def _chunk_view(chunk: Any) -> np.ndarray:
    """The values of one float64 chunk without nulls, as a view of its buffer."""
    return np.frombuffer(chunk.buffers()[1], dtype="<f8", count=len(chunk),
                         offset=chunk.offset * 8)


def sealed_column(col: Any, name: str) -> np.ndarray:
    """A sealed float64 array of the numeric Arrow ``ChunkedArray`` ``col`` (no nulls).

    Zero copy for one float64 chunk; otherwise the chunks are cast and concatenated
    into one private array.
    """
    import pyarrow as pa
    if not pa.types.is_float64(col.type):
        import pyarrow.compute as pc
        col = pc.cast(col, pa.float64(), safe=False)
    chunks = [c for c in col.chunks if len(c)]
    if not chunks:
        return seal_array(np.empty(0), name)
    if len(chunks) == 1:
        return seal_array(_chunk_view(chunks[0]), name)
    return seal_array(np.concatenate([_chunk_view(c) for c in chunks]), name)
