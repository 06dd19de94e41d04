"""A process-wide allocator setting that makes the video pipeline faster (glibc only)."""

from __future__ import annotations

__all__ = ["keep_freed_memory"]


def keep_freed_memory() -> bool:
    """Let glibc keep freed buffers for reuse instead of handing them back to the kernel.

    Each pair allocates and frees a few multi-MB arrays (flow, resized flow, masks).
    By default glibc returns such memory to the kernel on free (mmap'd chunks, trimmed
    thread-arena heaps), and the next pair page-faults it in again: on a 300-frame
    640×480 clip that was 0.5–0.8 s of system time out of 3.9 s. Fixing the mmap
    threshold at 32 MiB and the trim threshold at 256 MiB makes ``flowdir video`` ≈8%
    faster (``bench/video_bench.py``) for 2–8% more peak memory (``bench/video_memory.py``:
    313 vs 306 MB on 10 minutes of 1080p, 294 vs 272 MB on 10 s). It is process-wide,
    so the CLI and the batch workers call it; a program embedding flowdir may too.

    It also keeps every thread's allocations in one arena (``M_ARENA_MAX`` 1): by
    default each pool thread, the decoder's threads and the main thread get an arena
    of their own, each keeping its own freed buffers, so a freed 1080p array in one is
    no use to the next pair in another. On 1080p that was 50 MB of peak (450 → 399 MB
    on 15 s, ``bench/video_memory.py``) for the same CPU time: the pipeline's
    allocations are few and large (Python's small objects don't go through malloc).
    Call it before any thread starts. Returns False where the C library is not glibc.
    """
    import ctypes

    try:  # glibc's soname first: ctypes.util.find_library runs ldconfig (≈25 ms CPU)
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        import ctypes.util

        try:
            mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
        except (OSError, AttributeError):
            return False
    m_trim_threshold, m_mmap_threshold, m_arena_max = -1, -3, -8  # <malloc.h>
    return (
        bool(mallopt(m_mmap_threshold, 32 << 20))
        and bool(mallopt(m_trim_threshold, 256 << 20))
        and bool(mallopt(m_arena_max, 1))
    )
