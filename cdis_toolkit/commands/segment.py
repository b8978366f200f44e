"""``cdis segment``: the CDIS core on one scene, from its masks and superpoints to a prediction.

The command parses its flags into a :class:`~cdis_toolkit.segmentation.SegmentConfig` and
calls :func:`~cdis_toolkit.segmentation.segment_scene_dir`, the run that batch executors
share.
"""

from __future__ import annotations

from pathlib import Path

import click

from cdis_toolkit.commands.common import option_flag
from cdis_toolkit.core.params import PRESETS
from cdis_toolkit.options import split_pairs
from cdis_toolkit.progress import Progress
from cdis_toolkit.segmentation import (
    PREVIEW_FILE,
    SegmentConfig,
    label_map_sampler,
    resolve_params,
    segment_scene_dir,
)

__all__ = ["label_map_sampler", "resolve_params", "segment"]


@click.command("segment")
@click.argument("scene_dir", metavar="SCENE", type=click.Path(path_type=Path))
@click.option("--masks", "masks_name", default=None,
              help="Mask provider (see `cdis plugins`). Default: precomputed when the scene "
                   "has a masks/ folder, else the weights-free rgbd-graph.")
@click.option("--superpoints", "superpoints_name", default="felzenszwalb", show_default=True,
              help="Superpoint backend (see `cdis plugins`).")
@click.option("--out", "-o", "out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder (prediction, run.json, caches).")
@click.option("--preset", "preset_name", default="paper", show_default=True,
              type=click.Choice(list(PRESETS)), help="Parameter set of the core.")
@option_flag("--param", "param_pairs", "Core parameter key=value (repeatable), e.g. tau_co=0.3.")
@option_flag("--option", "options", "Mask provider option key=value (repeatable).")
@option_flag("--mask-option", "mask_options", "Mask provider option (same as --option).")
@option_flag("--superpoint-option", "superpoint_options",
             "Superpoint backend option key=value (repeatable).")
@click.option("--no-tracking", is_flag=True, help="Stage 1 off: every mask is its own track.")
@click.option("--no-merging", is_flag=True, help="Stage 2 off: tracks are not merged.")
@click.option("--no-consolidation", is_flag=True, help="Stage 3 off: no IoMin/CO pass.")
@click.option("--preview/--no-preview", default=True, show_default=True,
              help=f"Write {PREVIEW_FILE}: mesh | ground truth (if any) | prediction.")
def segment(scene_dir: Path, masks_name: str | None, superpoints_name: str, out: Path,
            preset_name: str, param_pairs: tuple[str, ...], options: tuple[str, ...],
            mask_options: tuple[str, ...], superpoint_options: tuple[str, ...],
            no_tracking: bool, no_merging: bool, no_consolidation: bool,
            preview: bool = True) -> None:
    """Segment SCENE (a cdis-scene/1 folder) into class-agnostic 3D instances with CDIS."""
    params = resolve_params(preset_name, param_pairs, no_tracking, no_merging, no_consolidation)
    config = SegmentConfig(masks=masks_name, mask_options=split_pairs((*options, *mask_options)),
                           superpoints=superpoints_name,
                           superpoint_options=split_pairs(superpoint_options),
                           preset=preset_name, params=params, preview=preview)
    outcome = segment_scene_dir(scene_dir, out, config, Progress("auto"))
    click.echo(outcome.summary())
