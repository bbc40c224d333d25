"""Bundle adjustment of a finished model: pycolmap's adjusters with the options this pipeline needs.

Why a final, converged adjustment: the incremental mapper's global adjustments stop early (their iteration
cap and tolerances are tuned for speed while the model grows), and on a large block of near-parallel
facade views the unconverged remainder is a smooth bend of the model, not noise. Measured on the paper's
scenario (412 images): the mapper's model had its facade cameras 3.6 cm (median) off the truth after one
similarity while the roof's were 1.6 cm, with a height-dependent pattern (the ends of each facade worst);
one more adjustment run to convergence (128 Levenberg-Marquardt steps, 122 s on one thread, cost -3 %)
brought all cameras to 1.5 cm and the facades to 1.4 cm, 0.5 cm for a facade aligned on its own.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BundleReport:
    """What one adjustment did."""

    iterations: int
    seconds: float
    initial_cost: float
    final_cost: float
    converged: bool
    reprojection_px: float

    def to_dict(self) -> dict:
        return asdict(self)


def bundle_adjust(rec, pose_priors: list, refine_intrinsics: bool, num_threads: int, loss_scale_px: float,
                  max_iterations: int | None = None, function_tolerance: float | None = None) -> BundleReport:
    """Adjust every registered image and point of ``rec`` in place, with the position priors when there are
    at least three for its images (they keep its scale and place; a merge loosens them first, see
    ``MergeConfig.ba_prior_std_factor``), else with three points' gauge fixed.

    The reprojections get a Cauchy loss of scale ``loss_scale_px`` (0: squared): a point of a wrong match, or
    the few bad observations a merged part brings along, would otherwise bend the cameras near them (on demo2
    one camera stayed 14 cm off with a squared loss, 2.7 cm with Cauchy at 1 px). ``max_iterations`` and
    ``function_tolerance`` override pycolmap's defaults (run to convergence for a final adjustment)."""
    import pycolmap

    opts = pycolmap.BundleAdjustmentOptions()
    if loss_scale_px > 0:
        opts.ceres.loss_function_type = pycolmap.LossFunctionType.CAUCHY
        opts.ceres.loss_function_scale = loss_scale_px
    opts.refine_focal_length = refine_intrinsics
    opts.refine_extra_params = refine_intrinsics
    opts.refine_principal_point = False
    solver = opts.ceres.solver_options
    solver.num_threads = num_threads
    if max_iterations is not None:
        solver.max_num_iterations = int(max_iterations)
    if function_tolerance is not None:
        solver.function_tolerance = float(function_tolerance)
    config = pycolmap.BundleAdjustmentConfig()
    for iid in rec.reg_image_ids():
        config.add_image(iid)
    data_ids = {im.data_id for im in rec.images.values() if im.has_pose}
    priors = [p for p in pose_priors if p.corr_data_id in data_ids]
    if len(priors) >= 3:
        prior_opts = pycolmap.PosePriorBundleAdjustmentOptions()
        ba = pycolmap.create_pose_prior_bundle_adjuster(opts, prior_opts, config, priors, rec)
    else:
        config.fix_gauge(pycolmap.BundleAdjustmentGauge.THREE_POINTS)
        ba = pycolmap.create_default_bundle_adjuster(opts, config, rec)
    t0 = time.perf_counter()
    summary = ba.solve()
    rec.update_point_3d_errors()
    cs = summary.ceres_summary
    report = BundleReport(int(cs.num_successful_steps + cs.num_unsuccessful_steps), time.perf_counter() - t0,
                          float(cs.initial_cost), float(cs.final_cost),
                          summary.termination_type == pycolmap.BundleAdjustmentTerminationType.CONVERGENCE,
                          float(rec.compute_mean_reprojection_error()))
    log.info("bundle adjustment: %d images, %d steps in %.1f s, cost %.4g -> %.4g%s, reprojection %.3f px",
             rec.num_reg_images(), report.iterations, report.seconds, report.initial_cost, report.final_cost,
             "" if report.converged else " (not converged)", report.reprojection_px)
    return report
