"""Evaluation against ground truth and reports.

Public API:

* :func:`swarmscan.evaluation.trajectory.write_tum` ``(path, t_s, poses)``, ``read_tum(path)``,
  ``trajectory_errors(est, gt, align="none") -> dict`` (MAE ± std, ATE RMSE, median, max: paper Table 1).
* :func:`swarmscan.evaluation.recon_metrics.evaluate_reconstruction` ``(run, recon=None, cfg=None)``.
* :func:`swarmscan.evaluation.coverage.run_coverage` ``(run, use="est") -> dict`` (+ ``coverage.png``).
* :func:`swarmscan.evaluation.evaluate.evaluate_run` ``(run)`` — all of it into ``metrics.json``.
* :func:`swarmscan.evaluation.report.write_report` ``(run) -> Path`` — ``report.html``.
"""
