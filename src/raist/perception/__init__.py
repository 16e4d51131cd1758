"""The video front end: egocentric video -> road-agent tracklets in 3-D -> ``Clip`` objects.

``video`` (decode, resample to 3 fps, resize, cut clips, intrinsics) -> ``detect`` (Faster R-CNN)
-> ``track`` (Deep SORT, IoU tracker) -> ``depth`` (MiDaS-family networks or given maps) ->
``lift`` (paper Eq. 1) -> ``extract`` (clips, the dataset on disk); ``sessions`` does the same for
HDD sessions with their labels. ``docs/perception.md`` describes units and options.
"""
