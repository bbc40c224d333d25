"""Typed configuration of the offline photogrammetry chain (``swarmscan reconstruct``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from swarmscan.errors import ConfigError


@dataclass
class FeatureConfig:
    """SIFT extraction."""

    max_features: int = 4000
    """Maximum SIFT features per image; matching time grows with it."""
    max_image_size_px: int = 1600
    """Images are downscaled so that their longer side is at most this many pixels before extraction."""


@dataclass
class MatchingConfig:
    """Which image pairs are matched, and how."""

    matcher: str = "auto"
    """``auto`` (pose-guided with poses, else sequential/exhaustive), ``pose``, ``sequential``, ``exhaustive``."""
    max_neighbors: int = 6
    """Pose-guided: at most this many partners per image, the best overlapping first."""
    min_overlap: float = 0.3
    """Pose-guided: minimum fraction of one view's footprint that falls inside the other view."""
    max_view_angle_deg: float = 60.0
    """Pose-guided: maximum angle between two optical axes for a pair."""
    scene_depth_m: float | None = None
    """Camera-to-surface distance for footprints; None: rough building box of mission.json, online map, D, 10 m."""
    sequential_overlap: int = 10
    """Sequential: each image is matched with this many following images."""
    exhaustive_max_images: int = 40
    """``auto`` without poses uses exhaustive matching only up to this many images."""
    vocab_tree_path: str | None = None
    """Optional COLMAP vocabulary-tree file; enables loop detection for sequential matching."""


@dataclass
class MergeConfig:
    """Merging models of one mapping run that share registered images (see ``recon/merge.py``)."""

    enabled: bool = True
    """Merge models that share images before placing them in the mission frame. Each model placed on its own
    by its priors is misplaced by the priors' drift (15-25 cm on demo2); the shared images tie the parts
    together to about a centimetre."""
    min_shared_images: int = 2
    """Fewest images registered in both models for a merge: two cameras with full poses already determine the
    similarity (one would leave the scale to its 3D points alone)."""
    min_common_points: int = 20
    """The similarity is estimated robustly from common tracks (3D points of both models seen by one keypoint
    of a shared image) plus the shared camera centres when at least this many agree; with fewer, from the
    shared cameras' poses alone."""
    max_error_depth_ratio: float = 0.01
    """RANSAC inlier threshold of the similarity, as a fraction of the target model's median camera-to-point
    distance (4 cm at 4 m: triangulation noise of the two models, not their misplacement)."""
    max_camera_residual_depth_ratio: float = 0.02
    """The merge is refused when any shared camera centre stays farther from its twin than this fraction of the
    median scene depth after the similarity (8 cm at 4 m, well under the priors' drift a merge is to remove;
    demo2's shared cameras agree to 3.6 cm): the models disagree about that image (a wrong registration), and
    merging would bend both."""
    max_camera_residual_deg: float = 2.0
    """The merge is refused when any shared camera's orientations in the two models differ by more than this
    after the similarity, degrees."""
    drop_disputed_images: bool = True
    """When the shared cameras disagree, drop each disputed image from the model where it observes fewer 3D
    points and try again (with bridging if too few shared images remain), rather than keep the models apart."""
    point_merge_depth_ratio: float = 0.02
    """A source point is fused with the target point seen by the same keypoint of a shared image when they lie
    within this fraction of the median scene depth after the similarity; farther, the source point keeps
    only its other observations."""
    min_bridge_matches: int = 12
    """Models that share too few registered images: an image of either model is registered into the other (PnP)
    when at least this many of its keypoints are verified matches of the other model's 3D points and as many are
    PnP inliers (0: no bridging). Low because round a building corner the links are few: on the small scenario
    the right facade's model is reached by one image each way round the back corner (34 and 18 inliers), on
    paper-sides the right facade's by its two corner views (22 and 14 inliers; with 15 it stayed apart, placed
    by its drifted priors). A wrong registration at so few inliers is caught by the shared cameras' agreement
    after the similarity (the small scenario's left facade's 10-inlier candidates disagreed by metres and were
    refused)."""
    ba_prior_std_factor: float = 10.0
    """The merged model's bundle adjustment holds each camera to its position prior with the prior's standard
    deviation times this. Loose because a part tied by a few images round a corner is otherwise turned about
    that seam by its priors' drift (small scenario, right facade merged through two corner images: the part's
    cameras 13 cm off with the priors as stored, 3.2 cm at 3x, 3.0 cm at 10x, as alone 1.5 cm); the priors then
    only hold the gauge, and the merged model is placed in the mission frame afterwards by one similarity."""
    ba_loss_scale_px: float = 1.0
    """Scale of the Cauchy loss on reprojections in the merged model's bundle adjustment, pixels (0: squared
    loss). Robust because wrong fused points and the parts' few bad observations would bend the cameras
    near them."""


@dataclass
class MappingConfig:
    """Structure from motion."""

    mapper: str = "auto"
    """``auto``, ``incremental`` (COLMAP, uses the priors in bundle adjustment) or ``global`` (GLOMAP)."""
    global_min_images: int = 800
    """``auto`` uses the global mapper directly from this many images on (faster on large sets)."""
    fallback_below_fraction: float = 0.95
    """``auto`` also tries the global mapper when incremental mapping registers less than this fraction."""
    use_pose_priors: bool = True
    """Use the drones' estimated positions as priors so the model is metric in the mission frame."""
    smoothed_priors: bool = True
    """Take the priors' positions from ``trajectories/<drone>.smoothed.tum`` where a run folder has one (the flight
    smoothed on all its target sightings, ``swarmscan smooth``: on paper-targets its positions' error is about a
    third lower than the flight's own, docs/localization.md, "After the flight") rather than from the estimates
    stored with the images."""
    default_prior_std_m: float = 0.5
    """Prior position standard deviation when the store does not give one, metres."""
    min_prior_std_m: float = 0.25
    """Priors are never trusted tighter than this, metres. The flight's own covariance is over-confident: it
    does not see the slow drift of visual odometry (decimetres over a facade), and priors held tighter than
    that bend the model instead of only placing and scaling it."""
    max_alignment_residual_sigmas: float = 1.5
    """A model whose camera centres stay farther than this many of their own priors' standard deviations
    (median) from them after the similarity alignment is rejected: it is broken (a wrong registration, a
    degenerate part of the flight), not merely offset. Each prior's deviation is the flight's own (start
    placement plus drift with the distance flown), so drifted priors far from the start do not make a
    sound model look broken."""
    max_far_from_prior_fraction: float = 0.2
    """... or when more than this fraction of its cameras stay beyond 3 of their sigmas: a part of the model
    registered in the wrong place, which the median does not see while the rest is sound."""
    refine_intrinsics: bool | None = None
    """Refine focal length/distortion in bundle adjustment; None: only when the camera is guessed."""
    min_model_images: int = 5
    """With priors, every model of at least this many images is kept (all are in the mission frame)."""
    min_registered_fraction: float = 0.3
    """Below this fraction of registered images the mapping stage fails (images do not overlap)."""
    merge: MergeConfig = field(default_factory=MergeConfig)
    """Merging of models that share images, before their alignment to the priors (part of the stage's
    settings, so a change reruns mapping)."""
    final_ba: bool = True
    """Run one more bundle adjustment of each kept model to convergence (see ``recon/bundle.py``: the mapper's
    stop early and leave the model bent; paper scenario cameras 2.2 -> 1.5 cm for 122 s on one thread)."""
    final_ba_max_iterations: int = 300
    """Iteration cap of that adjustment."""
    final_ba_function_tolerance: float = 1e-9
    """Relative cost change at which it counts as converged (Ceres' default is 1e-6)."""
    final_ba_loss_scale_px: float = 1.0
    """Scale of its Cauchy loss on reprojections, pixels (0: squared loss)."""


@dataclass
class DenseConfig:
    """CPU densification (StereoSGBM on rectified pairs) and fusion."""

    enabled: bool = True
    """Run densification and meshing at all."""
    max_image_size_px: int = 800
    """Images are downscaled to this longer side for stereo."""
    min_baseline_ratio: float = 0.06
    """Minimum baseline / scene depth of a stereo pair."""
    max_baseline_ratio: float = 1.4
    """Maximum baseline / scene depth of a stereo pair. Well above 1 because the plan spaces captures along a row
    by the footprint times (1 - overlap), which at the paper's 90 deg and 50 % is the distance D itself, and a
    drone flies closer than D where it drifted or kept its distance to an uneven wall: with 0.9 the neighbours in
    a row were never partners where the view's depth was D, and the band at each row's own height, seen by that
    row alone, had no stereo (paper scenario: completeness at 5 cm of the seen surface 77.2 -> 82.2 % with 1.1);
    with 1.1, d2's back facade, flown 4.5 m from the wall with captures 5.1 m apart, still had holes at each
    row's height (1.1 -> 1.4: back facade 81.0 -> 83.2 %, the seen surface 86.8 -> 87.4 %, precision 97.3 ->
    97.4 %)."""
    max_pair_angle_deg: float = 35.0
    """Maximum angle between the optical axes of a stereo pair (and, doubled, between a pair's and another pair's
    that could have measured what only the first one did: see ``keep_unverifiable``).
    35 rather than 25: completeness at 5 cm +0.9 points on the paper scenario (89.1 -> 90.1 % of the
    seen surface; precision 97.0 -> 95.8 %, F-score of the whole surface 77.2 -> 77.4 %) and +2.8 on small
    (92.2 -> 95.0 %; precision 94.0 -> 90.8 %, F 93.1 -> 92.8 %): the oblique pairs at the roof edges and the
    corners see what the straight ones do not, for a little precision (more for the mesh on small: F 90.7 ->
    88.7 %; ``bench/bench_dense_settings.py --dense max_pair_angle_deg=25 max_pair_angle_deg=35``)."""
    pairs_per_image: int = 4
    """Stereo partners per reference image. On the paper scenario 3 rather than 2: completeness at 5 cm after one
    similarity +2-4 points per face (front 63 -> 66 %, back 71 -> 73 %, roof 80 -> 84 %) for 1.33x the dense
    stage's CPU; 4 rather than 3 (with ``max_baseline_ratio`` 1.4): the seen surface 87.4 -> 89.1 %, precision
    97.4 -> 97.0 %, for 905 instead of 729 pairs."""
    voxel_m: float | None = None
    """Fusion voxel size, metres; None: 1.5 x the median pixel footprint."""
    min_views: int = 2
    """A stereo point is kept when this many distinct stereo pairs (itself included) measure the same depth
    (see ``consistency_px``)."""
    keep_unverifiable: bool = True
    """Also keep a pair's points that no other pair could have measured (outside both views of every other
    pair), on the strength of the pair's own left-right check. The plan spaces captures by the footprint times
    (1 - overlap): at the paper's 50 % a strip of facade is seen by exactly two images, one pair, and
    ``min_views`` alone dropped it whole (the ground floor of the small scenario's side facades, below the
    lowest row's partners from the row above). Where another pair could measure a point, it must agree."""
    max_disparity_gradient: float | None = 0.5
    """For that rule, another pair counts as able to measure a point only where the point's surface changes that
    pair's disparity by at most this many pixels per pixel (``PairDisparity.disparity_gradient``): block matching
    does not follow a surface steeply slanted to its baseline, so a pilaster's side seen by a pair along the
    facade (~1 px per px) is no veto. None: every pair that sees the point counts."""
    consistency_px: float = 1.5
    """Two pairs agree on a point when their depths differ by at most this many pixels of disparity (of both
    pairs' depth uncertainty summed): tolerant where stereo is imprecise (short baseline, far), strict where it
    is precise."""
    max_check_pairs: int = 40
    """Each pair's points are checked against at most this many other pairs, those that measured most of its
    surface (the check's time grows with it; agreement of one more pair is all ``min_views=2`` needs)."""
    block_size: int = 5
    """SGBM matching block size, pixels (odd)."""
    uniqueness_ratio: int = 2
    """SGBM: the best match's cost must beat the second best by this percentage (loose: see
    ``min_texture_std``)."""
    max_disparities: int = 256
    """Widest disparity search, pixels (a multiple of 16; SGBM's time and memory grow with it). A deeper range
    (wide baseline, far background) is cut at its far end."""
    min_texture_std: float = 1.0
    """Pixels whose 7x7 grey-level standard deviation is below this are not trusted (sky, flat paint). Low: the
    multi-view consistency check removes what SGBM guesses in weak texture; on demo2, 2.5 (and
    ``uniqueness_ratio`` 10) lost 9 % of the seen surface at 5 cm for 1 % more precision."""


@dataclass
class MeshConfig:
    """Poisson meshing and trimming."""

    enabled: bool = True
    """Build ``model.ply``/``model.glb`` from the fused cloud."""
    poisson_depth: int = 11
    """Octree depth of Poisson reconstruction. The octree spans the whole fused cloud (ground and neighbours
    included, ~150 m on the paper scenario), so depth 10 meant ~15 cm cells. Paper scenario, the trimmed mesh
    after one similarity, completeness at 5 cm of the seen surface: depth 10 72.2 %, 11 77.7 %, 12 79.6 %
    (the dense cloud itself 82.2 %); mesh file 12 / 50 / 167 MB, stage 38 / 135 / 302 s, peak RSS 2.5 / 4.7 GB
    at 11 / 12 (loaded machine)."""
    trim_distance_voxels: float = 3.0
    """Faces farther than this many fusion voxels from any fused point are cut away."""


@dataclass
class GeorefConfig:
    """Putting the model on the surveyed targets."""

    enabled: bool = True
    """Georeference on the targets when the run folder has a survey (``targets.json``)."""
    min_views: int = 2
    """Registered images a marker's corner must be found in to be triangulated."""
    max_reprojection_px: float = 2.0
    """A triangulated corner must reproject within this into every image it was found in, pixels."""
    min_markers: int = 3
    """Triangulated markers the similarity needs (and they must not lie on one line)."""
    max_residual_m: float = 0.10
    """The corners must fit their surveyed positions within this after the similarity (median), metres, else the
    model is left as the priors put it."""

    def __post_init__(self) -> None:
        if self.min_views < 2 or self.min_markers < 3:
            raise ConfigError(f"georef: min_views must be >= 2 and min_markers >= 3, got {self.min_views}, "
                              f"{self.min_markers}")
        if not (self.max_reprojection_px > 0 and self.max_residual_m > 0):
            raise ConfigError("georef: max_reprojection_px and max_residual_m must be > 0")


@dataclass
class ReconConfig:
    """Everything ``reconstruct`` needs; saved next to the outputs."""

    features: FeatureConfig = field(default_factory=FeatureConfig)
    """SIFT extraction."""
    matching: MatchingConfig = field(default_factory=MatchingConfig)
    """Pair selection and matching."""
    mapping: MappingConfig = field(default_factory=MappingConfig)
    """Structure from motion."""
    georef: GeorefConfig = field(default_factory=GeorefConfig)
    """The model put on the surveyed targets, when the run folder has them."""
    dense: DenseConfig = field(default_factory=DenseConfig)
    """Densification."""
    mesh: MeshConfig = field(default_factory=MeshConfig)
    """Meshing."""
    num_threads: int = 1
    """Threads for pycolmap and OpenCV (the machine is shared)."""
    min_images: int = 3
    """Fewer usable images than this is an input error."""
    default_hfov_deg: float = 65.0
    """Horizontal field of view assumed for photos without EXIF focal length."""
    skip_bad_images: bool = False
    """Skip unreadable or truncated images with a warning instead of failing the import."""

    def to_dict(self) -> dict:
        return asdict(self)
