"""Process-wide allocator settings for the video pipeline (glibc only)."""

from __future__ import annotations

__all__ = ["keep_freed_memory"]

#: glibc's ``mallopt`` once :func:`keep_freed_memory` has set it up (None: not called,
#: or not glibc); :func:`fit_frames` adjusts only a process that asked for it.
_mallopt = None

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD, _M_ARENA_MAX = -1, -3, -8  # <malloc.h>

#: The mmap threshold for small frames, bytes: their buffers are kept and reused.
_KEEP_BELOW = 32 << 20

#: Frames whose float32 plane (width × height × 4 bytes) is at least this big, bytes,
#: have their full-frame buffers mmap'd (see :func:`fit_frames`): 1280×720 and up.
LARGE_PLANE = 3 << 20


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
    Large frames then lower the mmap threshold again (:func:`fit_frames`).

    It also keeps every thread's allocations in one arena (``M_ARENA_MAX`` 1): by
    default each pool thread, the decoder's threads and the main thread get an arena
    of their own, each keeping its own freed buffers, so a freed 1080p array in one is
    no use to the next pair in another. On 1080p that was 50 MB of peak (450 → 399 MB
    on 15 s, ``bench/video_memory.py``) for the same CPU time: the pipeline's
    allocations are few and large (Python's small objects don't go through malloc).
    Call it before any thread starts. Returns False where the C library is not glibc.
    """
    global _mallopt
    import ctypes

    try:  # glibc's soname first: ctypes.util.find_library runs ldconfig (≈25 ms CPU)
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        import ctypes.util

        try:
            mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
        except (OSError, AttributeError):
            return False
    ok = (
        bool(mallopt(_M_MMAP_THRESHOLD, _KEEP_BELOW))
        and bool(mallopt(_M_TRIM_THRESHOLD, 256 << 20))
        and bool(mallopt(_M_ARENA_MAX, 1))
    )
    _mallopt = mallopt if ok else None
    return ok


def fit_frames(width: int, height: int) -> int | None:
    """Set the mmap threshold for frames of ``width`` × ``height`` px, if
    :func:`keep_freed_memory` set the allocator up in this process.

    On large frames (a float32 plane of :data:`LARGE_PLANE` bytes or more) buffers of
    a gray frame's size or more (the frames, 2 MB at 1080p; float32 planes, 8 MB; the
    flow, 16 MB) are mmap'd: freed, they go back to the kernel instead of leaving holes
    in the one heap that the next pair's differently ordered allocations only partly
    refill. On 1080p those holes were 50–95 MB of the heap (``mallinfo2``: 265 MB,
    170–195 MB in use) and grew over minutes; now the heap stays at ≈123 MB (≈102 in
    use) and the mmap'd buffers come and go (``bench/video_memory.py --before``, with
    the slice-threaded decoder and 2 frames prefetched: 420 → 379 MB on 15 s, 433 →
    389 MB on 1 minute). Fresh pages cost ≈4 ms of system time per 1080p pair (95 →
    99–101 ms CPU a frame; a frame-sized threshold costs no more than a plane-sized
    one, the flow's pages are most of it). Smaller frames keep the 32 MiB threshold:
    their buffers are reused, page faults would cost up to 8% there, and their holes
    are small.

    Parameters
    ----------
    width, height : int
        The frames' size as processed, px.

    Returns
    -------
    int or None
        The threshold set, bytes; None where the allocator was not set up.
    """
    if _mallopt is None:
        return None
    pixels = int(width) * int(height)
    threshold = _KEEP_BELOW if pixels * 4 < LARGE_PLANE else min(pixels, _KEEP_BELOW)
    _mallopt(_M_MMAP_THRESHOLD, threshold)
    return threshold
