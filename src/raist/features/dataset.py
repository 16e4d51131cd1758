"""Clips of a dataset split with their features, ready for training or risk identification."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

from tqdm import tqdm

from raist.data.clip import IMAGE_FIELDS, Clip
from raist.data.store import ClipStore
from raist.features.cache import FeatureExtractor


def load_with_features(
    store: ClipStore,
    clip_ids: Sequence[str],
    extractor: FeatureExtractor,
    *,
    chunk: int = 16,
    keep_images: bool = False,
    progress: bool = True,
    desc: str = "features",
    bar: tqdm | None = None,
) -> list[Clip]:
    """Load clips, attach features (cached when the extractor has a cache), drop the images.

    Clips are loaded ``chunk`` at a time, the next chunk in a background thread while the
    extractor works on this one, so that only two chunks' frames are in memory at once. Only
    the image fields the extractor reads are loaded (``FeatureExtractor.image_fields``).

    Args:
        store: the dataset.
        clip_ids: clips to load, in order.
        extractor: the frozen backbone (+ context encoder) with its cache.
        chunk: clips per extraction call.
        keep_images: keep frames / depth / instance in the returned clips.
        progress: show a progress bar.
        desc: label of the progress bar.
        bar: a progress bar to advance instead (e.g. one bar over several splits); it is
            left open.

    Returns:
        The clips, with ``features`` filled.
    """
    fields = IMAGE_FIELDS if keep_images else extractor.image_fields
    parts = [clip_ids[start : start + chunk] for start in range(0, len(clip_ids), chunk)]

    def read(part: Sequence[str]) -> list[Clip]:
        return [store.load(cid, images=fields) for cid in part]

    out: list[Clip] = []
    own = bar is None
    if bar is None:
        bar = tqdm(total=len(clip_ids), desc=desc, unit="clip", disable=not progress)
    # the next chunk is read (zlib and numpy release the GIL) while this one is extracted
    with ThreadPoolExecutor(max_workers=1) as reader:
        try:
            pending = reader.submit(read, parts[0]) if parts else None
            for k in range(len(parts)):
                assert pending is not None
                loaded = pending.result()
                pending = reader.submit(read, parts[k + 1]) if k + 1 < len(parts) else None
                for done in extractor.with_features(loaded):
                    if not keep_images:
                        done = dataclasses.replace(done, frames=None, depth=None,
                                                   instance=None)
                    out.append(done)
                bar.update(len(loaded))
        finally:
            if own:
                bar.close()
    return out


def default_cache_dir(data_dir: str | os.PathLike[str]) -> str:
    """Feature cache beside a dataset: ``<data>/features``."""
    return os.path.join(os.fspath(data_dir), "features")
