"""Offline photogrammetry on the CPU: pycolmap SfM with the flight's poses as priors, SGBM densification, mesh.

Public API:

* :func:`swarmscan.recon.pipeline.reconstruct` ``(source, out=None, cfg=None, rerun_from=None, until=None)``
  — the resumable chain ``import -> features -> matching -> mapping -> export -> dense -> mesh`` on a run
  folder or a plain photo folder; returns a summary dict (stages, timings, registered images).
* :class:`swarmscan.recon.config.ReconConfig` — every setting, typed and documented.
* :func:`swarmscan.recon.pairs.pose_guided_pairs` — which images to match, from estimated poses.
"""
