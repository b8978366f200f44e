"""``cdis masks``: run a 2D mask provider over a scene's frames and cache the label maps."""

from __future__ import annotations

import time
from pathlib import Path

import click
import numpy as np

from cdis_toolkit.commands.common import create_plugin, option_flag
from cdis_toolkit.masks import load_or_compute_masks, prepare_mask_cache
from cdis_toolkit.options import split_pairs
from cdis_toolkit.progress import Progress
from cdis_toolkit.scene import read_scene


@click.command("masks")
@click.argument("scene", type=click.Path(path_type=Path))
@click.option("--provider", "-p", default="rgbd-graph", show_default=True,
              help="Mask provider (see `cdis plugins`).")
@option_flag()
@click.option("--out", "-o", type=click.Path(path_type=Path), default=None,
              help="Output folder of <frame>.png + scores.json [default: SCENE/masks-PROVIDER].")
def masks(scene: Path, provider: str, options: tuple[str, ...], out: Path | None) -> None:
    """Compute a label map per frame of SCENE; frames already in the output are kept."""
    opened = read_scene(scene)
    plugin = create_plugin("masks", provider, options)
    target = out if out is not None else scene / f"masks-{provider}"
    prepare_mask_cache(target, opened, provider, split_pairs(options))
    cached = sum((target / f"{frame.id}.png").is_file() for frame in opened.frames)
    start = time.perf_counter()
    label_maps = load_or_compute_masks(opened, plugin, target, Progress("auto"))
    elapsed = time.perf_counter() - start
    computed = len(label_maps) - cached
    counts = [int(labels.max(initial=0)) for labels in label_maps]
    mean = float(np.mean(counts)) if counts else 0.0
    per_frame = f", {elapsed / computed:.2f} s a frame" if computed else ""
    click.echo(f"{len(label_maps)} frames ({computed} computed, {cached} reused), "
               f"{mean:.1f} masks a frame{per_frame} ({provider}) -> {target}")
