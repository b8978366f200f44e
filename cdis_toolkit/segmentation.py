"""One scene from its folder to a prediction: what ``cdis segment`` does, as a library call.

:func:`segment_scene_dir` is shared by the command and by every batch executor. Steps: read
the scene; get a label map per frame from a mask provider (cached under
``OUT/masks-<provider>``, except for ``precomputed`` masks that are on disk already); get
superpoints from a backend (cached as ``OUT/segs.json``); read the depth maps; resample the
label maps to the depth resolution by nearest neighbour through the two intrinsics (the
core works at the depth resolution); run the core; write ``prediction.npz``, the ScanNet
benchmark files, ``instances.ply``, ``preview.png`` and ``run.json`` (parameters, versions,
timings, counts).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import platform
import time
import warnings
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cdis_toolkit import __version__
from cdis_toolkit.atomic import write_text
from cdis_toolkit.core.params import CdisParams, preset
from cdis_toolkit.errors import InputError
from cdis_toolkit.hookspecs import SceneContext
from cdis_toolkit.masks import (
    SCORES_FILE,
    load_or_compute_masks,
    prepare_mask_cache,
    read_scores,
    write_scores,
)
from cdis_toolkit.mesh import Mesh
from cdis_toolkit.options import split_pairs
from cdis_toolkit.progress import Progress, Relay
from cdis_toolkit.scene import CdisWarning, Intrinsics, Scene, check_color_sizes, read_scene
from cdis_toolkit.superpoints import read_segs_json, write_segs_json

if TYPE_CHECKING:
    from cdis_toolkit.core import CoreResult

RUN_FORMAT = "cdis-run/1"
RUN_FILE = "run.json"
SEGS_FILE = "segs.json"
PREVIEW_FILE = "preview.png"
MASK_CHUNK = 32
"""Frames whose colour-resolution label maps are held at once."""
PRECOMPUTED = "precomputed"
WEIGHTS_FREE = "rgbd-graph"
"""The mask provider used when none is named and the scene has no ``masks/`` folder."""

__all__ = ["PREVIEW_FILE", "RUN_FILE", "SEGS_FILE", "SegmentConfig", "SegmentOutcome",
           "default_mask_provider", "label_map_sampler", "load_superpoints", "resolve_params",
           "segment_scene_dir", "write_preview"]


# --------------------------------------------------------------------------------------------
# What a run is given and what it gives back


@dataclass(frozen=True)
class SegmentConfig:
    """Everything besides the scene that decides a run's outputs.

    ``masks`` None picks :func:`default_mask_provider` per scene. Options are the plugin
    options as strings, as given on the command line.
    """

    masks: str | None = None
    mask_options: Mapping[str, str] = field(default_factory=dict)
    superpoints: str = "felzenszwalb"
    superpoint_options: Mapping[str, str] = field(default_factory=dict)
    preset: str = "paper"
    params: CdisParams = field(default_factory=lambda: preset("paper"))
    preview: bool = True

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: what :meth:`fingerprint` hashes."""
        return {"masks": self.masks, "mask_options": dict(sorted(self.mask_options.items())),
                "superpoints": self.superpoints,
                "superpoint_options": dict(sorted(self.superpoint_options.items())),
                "preset": self.preset, "params": self.params.to_dict(), "preview": self.preview}

    def fingerprint(self) -> str:
        """SHA-256 hex digest of the configuration and the toolkit version."""
        text = json.dumps({"version": __version__, **self.to_dict()}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class SegmentOutcome:
    """What one run produced: counts and timings (seconds), as recorded in ``run.json``."""

    scene: str
    out: Path
    masks: str
    frames: int
    num_instances: int
    counts: dict[str, int]
    core_timings: dict[str, float]
    timings: dict[str, float]

    def summary(self) -> str:
        """One line for the terminal."""
        c = self.counts
        used = (f"{c['masks']} of {c['masks_input']}" if c.get("masks_input", c["masks"])
                != c["masks"] else f"{c['masks']}")
        return (f"{self.scene}: {self.num_instances} instances from {used} masks in "
                f"{self.frames} frames ({c['tracks']} tracks, {c['identities']} after merging), "
                f"core {self.core_timings['total']:.2f} s, total {self.timings['total']:.1f} s "
                f"-> {self.out}")


def resolve_params(preset_name: str, pairs: Sequence[str], no_tracking: bool = False,
                   no_merging: bool = False, no_consolidation: bool = False) -> CdisParams:
    """The preset with ``--param`` overrides and the stage switches applied."""
    params = preset(preset_name).with_overrides(**split_pairs(pairs, "parameter"))
    return dataclasses.replace(params, tracking=params.tracking and not no_tracking,
                               merging=params.merging and not no_merging,
                               consolidation=params.consolidation and not no_consolidation)


def default_mask_provider(scene_dir: Path) -> str:
    """``precomputed`` when the scene has a ``masks/`` folder, else the weights-free one."""
    return PRECOMPUTED if (Path(scene_dir) / "masks").is_dir() else WEIGHTS_FREE


# --------------------------------------------------------------------------------------------
# Inputs of the core


def label_map_sampler(color: Intrinsics, depth: Intrinsics) -> np.ndarray | None:
    """Flat colour-pixel index (int64) for every depth pixel, -1 outside; None if equal.

    Both cameras are taken to share centre and orientation (registered RGB-D frames): a
    depth pixel's ray is mapped through the colour intrinsics to the nearest colour pixel.
    """
    if color == depth:
        return None
    v, u = np.mgrid[0:depth.height, 0:depth.width].astype(np.float64)
    uc = np.floor((u - depth.cx) / depth.fx * color.fx + color.cx + 0.5)
    vc = np.floor((v - depth.cy) / depth.fy * color.fy + color.cy + 0.5)
    inside = (uc >= 0) & (uc < color.width) & (vc >= 0) & (vc < color.height)
    index = np.where(inside, vc * color.width + uc, -1)
    return index.astype(np.int64).reshape(-1)


def _resample(labels: np.ndarray, sampler: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray:
    if sampler is None:
        return labels.astype(np.int32, copy=False)
    flat = labels.reshape(-1)
    out = np.where(sampler >= 0, flat[np.maximum(sampler, 0)], 0)
    return out.reshape(shape).astype(np.int32, copy=False)


def _label_maps(scene: Scene, provider: Any, cache_dir: Path | None, out: np.ndarray,
                progress: Progress) -> None:
    """Fill ``out`` (int32 T x H x W at depth resolution) with the provider's label maps."""
    sampler = label_map_sampler(scene.color_intrinsics, scene.depth_intrinsics)
    shape = (scene.depth_intrinsics.height, scene.depth_intrinsics.width)
    start = 0
    with progress.stage("masks", len(scene.frames)) as advance:
        for first in range(0, len(scene.frames), MASK_CHUNK):
            part = dataclasses.replace(scene, frames=scene.frames[first:first + MASK_CHUNK])
            for offset, labels in enumerate(load_or_compute_masks(part, provider, cache_dir,
                                                                  Relay(advance))):
                out[start + offset] = _resample(labels, sampler, shape)
            start += len(part.frames)
    if cache_dir is not None and (cache_dir / SCORES_FILE).is_file():
        # chunked calls leave scores.json ordered by chunk; restore the scene's frame order
        scores_path = cache_dir / SCORES_FILE
        order = [frame.id for frame in scene.frames]
        scores = read_scores(scores_path)
        if list(scores) != [i for i in order if i in scores] + sorted(set(scores) - set(order)):
            write_scores(scores_path, scores, order)


def _depths(scene: Scene, out: np.ndarray, progress: Progress) -> None:
    """Fill ``out`` (float32 T x H x W metres) with the frames' depth maps, decoded on
    several threads (PNG decoding releases the GIL)."""
    shape = out.shape[1:]
    from cdis_toolkit.core.chunks import thread_count

    with ThreadPoolExecutor(min(4, thread_count())) as pool, \
            progress.stage("depth", len(scene.frames)) as advance:
        for index, (frame, depth) in enumerate(
                zip(scene.frames, pool.map(lambda f: f.depth(), scene.frames), strict=True)):
            if depth.shape != shape:
                raise InputError(f"depth map of frame {frame.id} is {depth.shape[1]}x"
                                 f"{depth.shape[0]} but scene.json says {shape[1]}x{shape[0]}",
                                 scene.root)
            out[index] = depth
            advance(1)


def load_superpoints(mesh: Mesh, backend: Any, backend_name: str, options: dict[str, str],
                     context: SceneContext, cache: Path) -> tuple[np.ndarray, bool]:
    """Superpoints from ``cache`` (a segs.json) when it was made by the same backend and
    options for this mesh, else computed and written there. Returns (ids, reused)."""
    stamp = {"backend": backend_name, **{f"option.{k}": v for k, v in sorted(options.items())}}
    if cache.is_file():
        try:
            params = json.loads(cache.read_text()).get("params", {})
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
            params = {}
        if isinstance(params, dict) and all(params.get(k) == v for k, v in stamp.items()):
            try:
                return read_segs_json(cache, mesh.num_vertices), True
            except InputError:
                pass  # stale (other mesh): recompute
    segments = np.asarray(backend.compute(mesh, context))
    if segments.shape != (mesh.num_vertices,):
        raise InputError(f"superpoint backend {backend_name!r} returned {segments.shape} ids "
                         f"for {mesh.num_vertices} vertices")
    params = {**stamp, **dict(getattr(backend, "params", {}))}
    write_segs_json(cache, segments, context.name, params)
    return segments, False


def _check_vertices(mesh: Mesh, scene_dir: Path) -> None:
    bad = int(np.count_nonzero(~np.isfinite(mesh.vertices).all(axis=1)))
    if bad:
        raise InputError(f"mesh has {bad} vertices with non-finite (NaN or inf) coordinates; "
                         "CDIS needs every vertex in space", scene_dir / "mesh.ply")


# --------------------------------------------------------------------------------------------
# What reached the mesh


def count_lines(counts: Mapping[str, int]) -> list[str]:
    """The core's counts (:attr:`CoreResult.counts`) as a few lines for ``-v``."""
    c = dict(counts)
    if "masks_input" not in c:
        return [f"counts: {c}"]
    return [
        f"label maps: {c['masks_input']} masks, {c['masks']} used; dropped "
        f"{c['masks_dropped_small']} small, {c['masks_dropped_border']} at the border, "
        f"{c['masks_dropped_thin']} with no pixel on the tracking grid",
        f"frames: {c['frames']}, {c['frames_without_depth']} without valid depth, "
        f"{c['frames_without_mesh']} seeing no mesh vertex; {c['masks_unassociated']} used "
        f"masks never land on a superpoint",
        f"tracks {c['tracks']} ({c['tracks_dropped_short']} too short), associations "
        f"{c['associations']} ({c['associations_kept']} kept), identities "
        f"{c['identities']}, instances {c['instances']} ({c['instances_dropped_small']} "
        "too small)",
    ]


def _masks_place(scene: Scene, masks_name: str, config: SegmentConfig,
                 cache_dir: Path | None) -> Path | None:
    if cache_dir is not None:
        return cache_dir
    folder = config.mask_options.get("dir")
    return Path(folder) if folder else (scene.root / "masks" if scene.root else None)


def check_coverage(counts: Mapping[str, int], scene: Scene, masks_name: str,
                   config: SegmentConfig, cache_dir: Path | None = None) -> None:
    """Warn about frames and masks that never reached the mesh; raise when nothing did.

    The error names the first cause that explains an empty result: no valid depth at all,
    no masks, no camera seeing the mesh, or masks that cover no superpoint.
    """
    if "masks_input" not in counts:
        return
    root = scene.root if scene.root is not None else Path(scene.name)
    frames, no_depth, no_mesh = (counts["frames"], counts["frames_without_depth"],
                                 counts["frames_without_mesh"])
    if no_depth == frames:
        raise InputError(f"no frame has valid depth (all {frames} depth images are zero "
                         "everywhere, or depth_scale is wrong): nothing can be placed on the "
                         "mesh", root / "depth")
    if counts["masks_input"] == 0:
        raise InputError(f"the {masks_name} masks are empty in all {frames} frames: nothing "
                         "to segment", _masks_place(scene, masks_name, config, cache_dir))
    if no_depth + no_mesh == frames:
        raise InputError(f"no camera sees the mesh: in all {frames} frames no vertex lies in "
                         "view at the measured depth (poses far from the mesh, not "
                         "camera-to-world, or not OpenCV axes?)", root / "pose")
    if counts["associations"] == 0:
        raise InputError(f"none of the {counts['masks']} used masks lands on a superpoint of "
                         "the mesh (masks of another scene, or of another resolution?)",
                         _masks_place(scene, masks_name, config, cache_dir))
    if no_depth:
        warnings.warn(f"{root / 'depth'}: {no_depth} of {frames} frames have no valid depth "
                      "(zero everywhere); their masks cannot be placed on the mesh",
                      CdisWarning, stacklevel=2)
    if no_mesh:
        warnings.warn(f"{root / 'pose'}: {no_mesh} of {frames} frames see no mesh vertex at "
                      "their measured depth (pose far from the mesh?); their masks are unused",
                      CdisWarning, stacklevel=2)
    if 2 * counts["masks_unassociated"] > counts["masks"]:
        warnings.warn(f"{counts['masks_unassociated']} of {counts['masks']} used masks never "
                      "land on a superpoint of the mesh", CdisWarning, stacklevel=2)


# --------------------------------------------------------------------------------------------
# Outputs


def write_preview(path: Path, mesh: Mesh, instance_ids: np.ndarray,
                  ground_truth: np.ndarray | None, poses: np.ndarray | None = None) -> Path:
    """Picture of the result: mesh | ground truth (scannet200 instances) | prediction, with a
    legend; instances are counted as ``cdis evaluate --protocol scannet200`` counts them.
    The world's up direction comes from the camera ``poses`` (Nx4x4), else the mesh."""
    from cdis_toolkit.evaluation import get_protocol
    from cdis_toolkit.render import preview_image, write_png
    from cdis_toolkit.up_axis import detect_up

    protocol = get_protocol("scannet200")
    labels = protocol.label_array if ground_truth is not None else None
    return write_png(path, preview_image(mesh, instance_ids, ground_truth, labels,
                                         min_vertices=protocol.min_region_size, legend=True,
                                         up=detect_up(mesh, poses)))


def _versions() -> dict[str, str]:
    import numba
    import scipy

    return {"cdis-toolkit": __version__, "python": platform.python_version(),
            "numpy": np.__version__, "scipy": scipy.__version__, "numba": numba.__version__}


def _run_record(scene: Scene, masks: dict[str, Any], superpoints: dict[str, Any],
                config: SegmentConfig, result: CoreResult,
                timings: dict[str, float]) -> dict[str, Any]:
    return {
        "format": RUN_FORMAT,
        "command": "cdis segment",
        "scene": scene.name,
        "scene_path": str(scene.root.resolve()) if scene.root is not None else None,
        "masks": masks,
        "superpoints": superpoints,
        "preset": config.preset,
        "params": config.params.to_dict(),
        "versions": _versions(),
        "timings": {"core": {k: round(v, 4) for k, v in result.timings.items()},
                    **{k: round(v, 4) for k, v in timings.items()}},
        "counts": result.counts,
        "instances": result.num_instances,
    }


# --------------------------------------------------------------------------------------------
# The run


def _create(kind: str, name: str, options: Mapping[str, str]) -> Any:
    from cdis_toolkit.registry import get_registry

    return get_registry().create(kind, name, dict(options))


def segment_scene_dir(scene_dir: Path, out: Path, config: SegmentConfig,
                      progress: Progress | None = None) -> SegmentOutcome:
    """Segment the ``cdis-scene/1`` folder ``scene_dir`` into ``out``; see the module doc."""
    from cdis_toolkit.core import STAGES, segment_scene
    from cdis_toolkit.predictions import Prediction, write_prediction

    progress = progress if progress is not None else Progress("quiet")
    scene_dir, out = Path(scene_dir), Path(out)
    started = time.perf_counter()
    timings: dict[str, float] = {}
    masks_name = config.masks or default_mask_provider(scene_dir)
    provider = _create("masks", masks_name, config.mask_options)
    backend = _create("superpoints", config.superpoints, config.superpoint_options)
    scene = read_scene(scene_dir)
    if not scene.frames:
        raise InputError("no frame has a valid pose (every pose has a non-finite entry)",
                         scene_dir / "pose")
    mesh = scene.mesh()
    _check_vertices(mesh, scene_dir)
    check_color_sizes(scene)
    ground_truth = scene.ground_truth() if config.preview else None  # checked before any work
    timings["read_scene"] = time.perf_counter() - started
    progress.detail(f"{scene.name}: {len(scene.frames)} frames, {mesh.num_vertices} vertices, "
                    f"masks {masks_name} {dict(config.mask_options)}, superpoints "
                    f"{config.superpoints} {dict(config.superpoint_options)}, preset "
                    f"{config.preset}", 2)
    progress.detail(f"parameters: {config.params.to_dict()}", 2)
    if config.masks is None:
        progress.note(f"{scene.name}: masks from {masks_name} (name another with --masks)")

    clock = time.perf_counter()
    k = scene.depth_intrinsics
    frames = len(scene.frames)
    label_maps = np.zeros((frames, k.height, k.width), dtype=np.int32)
    cache_dir = None if masks_name == PRECOMPUTED else out / f"masks-{masks_name}"
    if cache_dir is not None:
        prepare_mask_cache(cache_dir, scene, masks_name, dict(config.mask_options))
    _label_maps(scene, provider, cache_dir, label_maps, progress)
    timings["masks"] = time.perf_counter() - clock

    clock = time.perf_counter()
    progress.note("superpoints ...")
    superpoint_options = dict(config.superpoint_options)
    try:
        segments, reused = load_superpoints(mesh, backend, config.superpoints,
                                            superpoint_options,
                                            SceneContext(scene.name, scene.root), out / SEGS_FILE)
    except InputError as exc:  # a backend's complaint about the mesh names no file
        if exc.path is not None:
            raise
        raise InputError(str(exc), scene_dir / "mesh.ply") from None
    timings["superpoints"] = time.perf_counter() - clock

    clock = time.perf_counter()
    depths = np.zeros((frames, k.height, k.width), dtype=np.float32)
    _depths(scene, depths, progress)
    poses = np.stack([frame.pose for frame in scene.frames])
    timings["read_depth"] = time.perf_counter() - clock

    progress.note("CDIS core ...")
    result = segment_scene(depths, poses, k, label_maps, mesh.vertices, segments, config.params)
    del depths, label_maps
    progress.detail("core: " + ", ".join(f"{stage} {result.timings[stage]:.2f} s"
                                         for stage in STAGES))
    progress.detail("read: " + ", ".join(f"{step} {seconds:.2f} s"
                                         for step, seconds in timings.items()))
    for line in count_lines(result.counts):
        progress.detail(line)
    check_coverage(result.counts, scene, masks_name, config, cache_dir)

    clock = time.perf_counter()
    write_prediction(out, scene.name, Prediction(result.instance_ids, result.scores), mesh)
    if config.preview:
        write_preview(out / PREVIEW_FILE, mesh, result.instance_ids, ground_truth, poses)
    timings["write"] = time.perf_counter() - clock
    timings["total"] = time.perf_counter() - started
    masks_record = {"provider": masks_name, "options": dict(config.mask_options),
                    # relative to run.json's folder: the same wherever the output is built
                    "cache": cache_dir.name if cache_dir is not None else None}
    superpoints_record = {"backend": config.superpoints, "options": superpoint_options,
                          "count": int(segments.max()) + 1 if segments.size else 0,
                          "reused_cache": reused}
    record = _run_record(scene, masks_record, superpoints_record, config, result, timings)
    write_text(out / RUN_FILE, json.dumps(record, indent=2) + "\n")
    return SegmentOutcome(scene=scene.name, out=out, masks=masks_name, frames=frames,
                          num_instances=result.num_instances, counts=dict(result.counts),
                          core_timings=dict(result.timings), timings=timings)
