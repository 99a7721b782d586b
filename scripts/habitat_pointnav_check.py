#!/usr/bin/env python3
"""Loads socnav dataset splits with habitat-lab's own `PointNavDatasetV1`.

Not part of CI (habitat-lab is not a dependency). Seen working with habitat-lab 0.3.3
(`pip install habitat-lab==0.3.320250127`) on Python 3.9 without habitat-sim; its configs do
not import on Python 3.11.

    python scripts/habitat_pointnav_check.py DATASET_ROOT SCENES_DIR SPLIT...

For each split: habitat's episode count, and that every episode's scene file exists under
SCENES_DIR (habitat's resolution: a leading data/scene_datasets/ stripped, SCENES_DIR joined).
Exits non-zero on the first split that fails.
"""
import importlib
import importlib.abc
import importlib.machinery
import os
import sys
import types

# habitat-sim (conda only) and its magnum bindings are imported by habitat-lab's simulator
# modules at import time; the dataset loader never calls them, so without habitat-sim every
# `habitat_sim.*` / `magnum.*` / `corrade.*` module is an empty stub whose attributes are placeholder classes.
class _Placeholder(type):
    def __getattr__(cls, attr):
        return _Placeholder(attr, (_Anything,), {})


class _Anything:
    def __init__(self, *args, **kwargs):
        pass

    def __getattr__(self, attr):
        return _Anything()

    def __call__(self, *args, **kwargs):
        return _Anything()


class _StubFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    ROOTS = ("habitat_sim", "magnum", "corrade")

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.ROOTS:
            return importlib.machinery.ModuleSpec(name, self, is_package=True)
        return None

    def create_module(self, spec):
        m = types.ModuleType(spec.name)
        m.__path__ = []
        m.__getattr__ = lambda attr: _Placeholder(attr, (_Anything,), {})
        return m

    def exec_module(self, module):
        pass


for _root in _StubFinder.ROOTS:
    try:
        importlib.import_module(_root)
    except ImportError:
        sys.meta_path.append(_StubFinder())
        break

from omegaconf import OmegaConf  # noqa: E402
from habitat.datasets.pointnav.pointnav_dataset import PointNavDatasetV1  # noqa: E402


def main() -> int:
    if len(sys.argv) < 4:
        print(__doc__.strip().splitlines()[0], file=sys.stderr)
        print("usage: habitat_pointnav_check.py DATASET_ROOT SCENES_DIR SPLIT...", file=sys.stderr)
        return 2
    root, scenes_dir, splits = sys.argv[1], sys.argv[2], sys.argv[3:]
    for split in splits:
        cfg = OmegaConf.create(
            {
                "type": "PointNav-v1",
                "split": split,
                "scenes_dir": scenes_dir,
                "content_scenes": ["*"],
                "data_path": os.path.join(root, "{split}", "{split}.json.gz"),
            }
        )
        ds = PointNavDatasetV1(cfg)
        missing = sorted({e.scene_id for e in ds.episodes if not os.path.isfile(e.scene_id)})
        people = sum(1 for e in ds.episodes if "people" in (e.info or {}))
        print(
            f"{root} {split}: {len(ds.episodes)} episodes, {len(set(e.scene_id for e in ds.episodes))} "
            f"scenes, {people} with info.people, {len(missing)} scene files missing"
        )
        if not ds.episodes or missing:
            print(f"{split}: missing scenes {missing[:3]}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
