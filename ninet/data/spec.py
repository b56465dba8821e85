"""Dataset spec strings: one name for a dataset everywhere on the CLI.

``KIND:PATH[@OPTION…]``, several joined by commas::

    sceneflow:/data/sceneflow@final@test   kitti2015:/data/kitti15@noc      kitti:/data/k12,/data/k15
    middlebury:/data/MiddEval3@Q           folder:/data/pairs               folder:/data@left=*_L.png@right=*_R.png
    drivingstereo:/data/drivingstereo      eth3d:/data/eth3d                karlsruhe:/data/karlsruhe
    kitti_raw:/data/kitti_raw              proxy:/runs/proxies (``ninet proxies``: SGBM proxies as ground truth)
    synth          synth:2000        synth:500@320x640@textures=/photos@seed=7

Options: a split (``train``, ``val``, ``test``, ``training``, ``all``), then per kind: Scene Flow
``clean``/``final``; KITTI ``occ``/``noc`` and ``normals=DIR`` (pseudo-normal cache); Middlebury
``F``/``H``/``Q`` and ``perfect``/``imperfect``; folder ``left=GLOB``, ``right=GLOB``, ``disp=GLOB``;
synth ``HxW``, ``textures=DIR``, ``seed=N``, ``val`` (the held-out seed range) and any generator
setting of :class:`~ninet.data.synth.config.SynthConfig` (``objects=10:30``, ``photo_fraction=0.9``; ranges
``min:max``).

Whole-folder kinds (:data:`WHOLE_FOLDER_KINDS`: ``middlebury``, ``drivingstereo``, ``eth3d``,
``karlsruhe``, ``kitti_raw``) read every pair of the folder named, whatever split the caller asks for
(training's ``train``, validation's ``val``): what a folder is used for is its role
(:mod:`ninet.data.roles`). A split written in the spec selects the layout's own halves
(``drivingstereo:…@test``, ``eth3d:…@training``). :data:`NATURAL_SPLITS` is the split ``ninet eval``
takes for each kind when none is given.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from torch.utils.data import ConcatDataset, Dataset

from ninet.data.base import Transform
from ninet.errors import ConfigError, DataError

KINDS = (
    "sceneflow", "kitti2012", "kitti2015", "kitti", "middlebury", "folder",
    "drivingstereo", "eth3d", "karlsruhe", "kitti_raw", "proxy", "synth",
)  # fmt: skip
SPLIT_WORDS = ("train", "val", "test", "training", "all")
#: kinds whose spec names one folder read whole (module docstring); their loader takes ``(root, split)``
WHOLE_FOLDER_KINDS = ("middlebury", "drivingstereo", "eth3d", "karlsruhe", "kitti_raw", "proxy")
#: the split each kind is evaluated on when none is given: Scene Flow's official TEST, KITTI's held-out
#: ``val``, synth's held-out seeds; the whole folder elsewhere
NATURAL_SPLITS = {
    "sceneflow": "test", "kitti2012": "val", "kitti2015": "val", "kitti": "val", "synth": "val",
    **{kind: "all" for kind in ("folder", *WHOLE_FOLDER_KINDS)},
}  # fmt: skip
DEFAULT_SPLIT = "all"


@dataclass(frozen=True)
class DatasetSpec:
    """A parsed spec: ``kind``, its comma-separated ``paths``, ``flags`` and ``options`` (key=value)."""

    kind: str
    paths: tuple[str, ...]
    flags: tuple[str, ...]
    options: dict[str, str]
    text: str

    @property
    def split(self) -> str | None:
        return next((f for f in self.flags if f in SPLIT_WORDS), None)


def _starts_spec(piece: str) -> bool:
    return piece.split("@")[0] == "synth" or piece.split(":", 1)[0] in KINDS and ":" in piece


def parse_specs(text: str) -> list[DatasetSpec]:
    """Split ``"kitti:/a,/b,synth:100"`` into specs: a comma piece without a ``KIND:`` continues the previous spec."""
    pieces = [p for p in text.split(",") if p.strip()]
    if not pieces:
        raise DataError("empty dataset spec")
    groups: list[list[str]] = []
    for piece in pieces:
        if _starts_spec(piece.strip()) or not groups:
            groups.append([piece.strip()])
        else:
            groups[-1].append(piece.strip())
    return [parse_spec(",".join(group)) for group in groups]


def parse_spec(text: str) -> DatasetSpec:
    """Parse one spec; an unknown kind raises DataError listing the known ones."""
    head, *raw_options = text.split("@")
    kind, _, body = head.partition(":")
    if kind not in KINDS:
        raise DataError(f"unknown dataset spec '{text}': expected one of {', '.join(k + ':PATH' for k in KINDS[:-1])}, synth, synth:N")
    if kind != "synth" and not body:
        raise DataError(f"dataset spec '{text}': {kind} needs a path ({kind}:PATH)")
    flags = tuple(o for o in raw_options if "=" not in o)
    options = dict(o.split("=", 1) for o in raw_options if "=" in o)
    paths = tuple(p for p in body.split(",") if p) if body else ()
    return DatasetSpec(kind, paths, flags, options, text)


def _flag(spec: DatasetSpec, allowed: tuple[str, ...], default: str | None) -> str | None:
    chosen = [f for f in spec.flags if f in allowed]
    return chosen[-1] if chosen else default


def _check_options(spec: DatasetSpec, flags: tuple[str, ...], keys: tuple[str, ...]) -> None:
    unknown = [f for f in spec.flags if f not in flags + SPLIT_WORDS and not re.fullmatch(r"\d+x\d+", f)]
    unknown += [k for k in spec.options if k not in keys]
    if unknown:
        raise DataError(f"dataset spec '{spec.text}': unknown option(s) {', '.join(unknown)} for {spec.kind}")


def open_spec(spec: DatasetSpec, split: str = "train", transform: Transform | None = None, seed: int = 0) -> Dataset:
    """The dataset a parsed spec names (``split`` unless the spec states one)."""
    from ninet.data import drivingstereo, eth3d, folder, karlsruhe, kitti, kitti_raw, middlebury, proxies, sceneflow
    from ninet.data.synth import dataset as synth_dataset

    split = spec.split or split
    if spec.kind == "sceneflow":
        _check_options(spec, ("clean", "final"), ())
        sf_split = {"val": "test", "training": "train"}.get(split, split)
        return sceneflow.sceneflow(spec.paths[0], sf_split, _flag(spec, ("clean", "final"), "clean"), transform, seed)
    if spec.kind in ("kitti2012", "kitti2015", "kitti"):
        _check_options(spec, ("occ", "noc"), ("normals",))
        gt = _flag(spec, ("occ", "noc"), "occ")
        if spec.kind == "kitti":
            if len(spec.paths) != 2:
                raise DataError(f"dataset spec '{spec.text}': kitti needs two paths, kitti:PATH2012,PATH2015")
            return kitti.kitti_mixed(*spec.paths, split, gt, transform, seed, spec.options.get("normals"))
        return kitti.kitti(spec.paths[0], spec.kind, split, gt, transform, seed, spec.options.get("normals"))
    if spec.kind == "middlebury":
        _check_options(spec, ("F", "H", "Q", "perfect", "imperfect"), ())
        return middlebury.middlebury(spec.paths[0], _flag(spec, ("F", "H", "Q"), None), _flag(spec, ("perfect", "imperfect"), None), transform, seed)
    if spec.kind in ("drivingstereo", "eth3d", "karlsruhe", "kitti_raw", "proxy"):
        _check_options(spec, (), ())
        loader = {"drivingstereo": drivingstereo.drivingstereo, "eth3d": eth3d.eth3d, "karlsruhe": karlsruhe.karlsruhe,
                  "kitti_raw": kitti_raw.kitti_raw, "proxy": proxies.proxies}[spec.kind]  # fmt: skip
        return loader(spec.paths[0], spec.split or "all", transform, seed)
    if spec.kind == "folder":
        _check_options(spec, (), ("left", "right", "disp"))
        return folder.folder(spec.paths[0], spec.options.get("left"), spec.options.get("right"), spec.options.get("disp"), transform, seed)
    # synth
    from ninet.data.synth.config import SynthConfig

    generator_keys = tuple(k for k in spec.options if k not in ("textures", "seed"))
    try:
        generator = SynthConfig.parse_overrides({k: spec.options[k] for k in generator_keys})
    except ConfigError as exc:
        raise DataError(f"dataset spec '{spec.text}': {exc}") from None
    _check_options(spec, ("val", "validation"), ("textures", "seed", *generator_keys))
    count = synth_dataset.DEFAULT_COUNT
    if spec.paths:
        if not spec.paths[0].isdigit() or int(spec.paths[0]) <= 0:
            raise DataError(f"dataset spec '{spec.text}': synth:N needs a positive scene count, got '{spec.paths[0]}'")
        count = int(spec.paths[0])
    size = next((f for f in spec.flags if re.fullmatch(r"\d+x\d+", f)), "320x640")
    height, width = (int(v) for v in size.split("x"))
    try:
        return synth_dataset.SyntheticDataset(
            count,
            height,
            width,
            seed=int(spec.options.get("seed", seed)),
            textures=spec.options.get("textures"),
            transform=transform,
            validation=split in ("val", "validation", "test") or "val" in spec.flags or "validation" in spec.flags,
            generator=generator,
        )
    except ConfigError as exc:  # a generator setting out of its range
        raise DataError(f"dataset spec '{spec.text}': {exc}") from None


class StereoConcat(ConcatDataset):
    """Several datasets as one (training on a mix); forwards ``set_epoch`` and merges reports."""

    def __init__(self, datasets: list[Dataset], name: str):
        super().__init__(datasets)
        self.name = name
        self.problems = [p for d in datasets for p in getattr(d, "problems", [])]

    def set_epoch(self, epoch: int) -> None:
        for dataset in self.datasets:
            if hasattr(dataset, "set_epoch"):
                dataset.set_epoch(epoch)

    def splits(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for dataset in self.datasets:
            for split, n in dataset.splits().items():
                key = f"{dataset.name}/{split}"
                counts[key] = counts.get(key, 0) + n
        return counts


def open_dataset(text: str, split: str = "train", transform: Transform | None = None, seed: int = 0, **_: Any) -> Dataset:
    """Open a spec string (one or several, comma-joined) as one dataset of :class:`StereoSample`.

    Raises:
        DataError: unknown kind, bad option, missing folder or empty layout, naming the path.
    """
    datasets = [open_spec(spec, split, transform, seed) for spec in parse_specs(text)]
    return datasets[0] if len(datasets) == 1 else StereoConcat(datasets, text)
