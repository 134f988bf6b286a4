"""Read and write the HumanML3D folder layout; a torch ``Dataset`` that works on the real folder too.

Layout (as in HumanML3D and every MDM-family repository)::

    <root>/new_joint_vecs/<id>.npy   (N, 263) float32 features
    <root>/new_joints/<id>.npy       (N, 22, 3) float32 global joints (T of the features)
    <root>/texts/<id>.txt            one line per annotation: caption#word/POS ...#start#end
    <root>/Mean.npy, <root>/Std.npy  (263,) float32
    <root>/train.txt, val.txt, test.txt, all.txt   one id per line

Loader rules follow MDM / OmniControl's ``Text2MotionDatasetV2`` (HumanML3D options): clips with
40 <= N < 200 frames; an annotation with ``start``/``end`` (seconds) cuts ``motion[int(start*20):
int(end*20)]`` into a sub-clip of its own (dropped if outside the length range); every sample is
cropped to a multiple of ``unit_length = 4`` frames (with probability 1/3 one more unit is removed),
from a random start, z-normalised with Mean/Std, and zero-padded to ``max_motion_length = 196``.
"""
from __future__ import annotations

import json
import os
import stat
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from ..checks import as_int
from ..paths import REPO
from ..atomic import (UnsafeFileError, hold_previous, lock, previous_superseded, read_small, restore_previous, staged, sweep,
                      temp_path)
from ..representation import FEATURE_DIM, Normalizer, block_mean_std, features_to_joints_np, joints_to_features
from ..skeleton import FPS

SPLITS = ("train", "val", "test")
MAX_SECONDS = 1e6   # an annotation's start/end: far beyond any clip, still a frame index


# ------------------------------------------------------------------------------------------ writing
CLIP_FOLDERS = {"new_joint_vecs": ".npy", "new_joints": ".npy", "texts": ".txt"}  # one file per id listed in all.txt
LAYOUT = frozenset({*CLIP_FOLDERS, "Mean.npy", "Std.npy", "train.txt", "val.txt", "test.txt", "all.txt", "config.json"})
_PROTECTED_NAMES = ("", ".", "..", "~", "/")


class DatasetTargetError(FileExistsError, ValueError):
    """The folder a dataset would be written to is one the package must not replace."""


def _save_npy(path: Path, array: np.ndarray):
    with open(path, "wb") as f:  # inside the staged folder, which appears whole or not at all
        np.save(f, array)


def _protected() -> set[Path]:
    """The working directory, the home folder, the checkout and every folder above them."""
    repo = REPO
    out = set()
    for p in (Path.cwd().resolve(), Path.home().resolve(), repo):
        out |= {p, *p.parents}
    return out


def _small_text(path: Path) -> str | None:
    """``path`` as text if it is a plain file of at most 1 MiB (None if missing or not UTF-8); a FIFO, a device,
    a link or a huge file is an :class:`~humous_lite.atomic.UnsafeFileError` naming it (nothing blocks)."""
    try:
        return read_small(path).decode("utf-8")
    except UnsafeFileError:
        raise
    except (OSError, UnicodeDecodeError):
        return None


def _written_here(root: Path) -> bool:
    """True for a folder this package wrote: its ``config.json`` is the one :func:`write_humanml3d` records."""
    text = _small_text(root / "config.json")  # an unsafe one raises: refused by name, not called "missing"
    try:
        config = json.loads(text or "null")
    except ValueError:
        return False
    return isinstance(config, dict) and ("generator_version" in config or config.get("written_by") == "humous_lite")


def _plain_file(path: Path) -> bool:
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return False


def _strangers(root: Path, limit: int = 5) -> list[str]:
    """Up to ``limit`` entries under ``root`` that a dataset of this package does not hold (links are named,
    never followed): names outside the layout, anything nested in a clip folder, a clip all.txt lacks, anything
    that is not a plain file. An unsafe all.txt is an :class:`~humous_lite.atomic.UnsafeFileError`."""
    ids = set((_small_text(root / "all.txt") or "").split())
    found = []
    for top, dirs, files in os.walk(root):
        rel = Path(top).relative_to(root)
        where = rel.as_posix()
        if where != "." and where not in CLIP_FOLDERS and not dirs and not files:
            found.append(where + "/")  # an empty folder of the user's
        found += [(rel / d).as_posix() + "/" for d in dirs if (root / rel / d).is_symlink()]
        for f in files:
            name, suffix = os.path.splitext(f)
            ours = (where == "." and f in LAYOUT and f not in CLIP_FOLDERS) or (CLIP_FOLDERS.get(where) == suffix and name in ids)
            if not ours or not _plain_file(root / rel / f):  # a link, a FIFO: never a file of ours
                found.append((rel / f).as_posix())
        if len(found) >= limit:
            break
    return sorted(found)[:limit]


def check_target(root, overwrite: bool = False) -> Path:
    """``root`` resolved, if a dataset may be written there; otherwise a :class:`DatasetTargetError`.

    A new folder, or an empty one, is always fine. With ``overwrite`` an existing folder is replaced only
    when this package wrote it (its recorded ``config.json``) and nothing anywhere under it lies outside
    the HumanML3D layout (an unknown file is named: replacing the folder would delete it). The working
    directory, the home folder, the checkout and anything above them are refused.
    """
    if str(root).strip() in _PROTECTED_NAMES:
        raise DatasetTargetError(f"root: expected a dataset folder such as data/synthetic, got {str(root)!r}")
    path = Path(root).expanduser().resolve()
    if path in _protected():
        raise DatasetTargetError(f"root: expected a dataset folder below the working directory, got {str(root)!r} "
                                 f"({path} is the working directory, the home folder or a folder above them)")
    if not path.exists() or (path.is_dir() and not any(path.iterdir())):
        return path
    if not overwrite:
        raise DatasetTargetError(f"root: {root} already exists (pass overwrite=True to replace it)")
    if not path.is_dir():
        raise DatasetTargetError(f"root: expected a folder to replace, got the file {path}")
    try:
        strangers, written_here = _strangers(path), _written_here(path)
    except UnsafeFileError as e:
        raise DatasetTargetError(f"root: refusing to replace {path}: {e}") from None
    if not written_here:
        why = f"it holds files that are not part of a dataset: {strangers}" if strangers else \
            "it has no config.json recorded by humous_lite"
        raise DatasetTargetError(f"root: {path} was not written by humous_lite ({why}); refusing to replace it. "
                                 "Choose a new folder or remove it yourself")
    if strangers:
        raise DatasetTargetError(f"root: {path} holds files humous_lite did not write, which replacing it would delete: "
                                 f"{strangers}; move them away or choose a new folder")
    return path


def _fill(tmp: Path, motions, splits: dict, config: dict):
    """Every file of the layout into the (new, empty) folder ``tmp``."""
    for sub in ("new_joint_vecs", "new_joints", "texts"):
        (tmp / sub).mkdir()
    feats = {}
    for m in motions:
        f = joints_to_features(m.joints)
        feats[m.name] = f
        _save_npy(tmp / "new_joint_vecs" / f"{m.name}.npy", f)
        _save_npy(tmp / "new_joints" / f"{m.name}.npy", features_to_joints_np(f).astype(np.float32))
        (tmp / "texts" / f"{m.name}.txt").write_text("\n".join(c.line() for c in m.captions) + "\n")
    mean, std = block_mean_std([feats[n] for n in splits["train"]])
    _save_npy(tmp / "Mean.npy", mean)
    _save_npy(tmp / "Std.npy", std)
    for split in SPLITS:
        (tmp / f"{split}.txt").write_text("".join(f"{n}\n" for n in splits[split]))
    (tmp / "all.txt").write_text("".join(f"{m.name}\n" for m in motions))
    (tmp / "config.json").write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")


def write_humanml3d(root, motions, splits: dict, config: dict | None = None, overwrite: bool = False) -> Path:
    """Write synthetic motions (``synthetic.SyntheticMotion``) as a HumanML3D folder at ``root``.

    ``splits`` maps "train", "val", "test" to lists of motion names. Mean/Std are computed on the
    train split only (HumanML3D's script uses every clip; keeping test clips out of the statistics is
    the safer choice for a benchmark). ``new_joints`` holds T(features), exactly like HumanML3D's
    ``recover_from_ric`` output. The folder is written next to ``root`` under a temporary name and
    renamed at the end, so an interrupted write (or a full or read-only disk) never leaves a half-written
    dataset behind and keeps the old one. One writer per folder: a second one gets a clear error. ``config``
    is recorded in ``config.json`` (which is how ``overwrite`` recognises a folder this package wrote;
    see :func:`check_target`).
    """
    root = check_target(root, overwrite)
    names = {m.name for m in motions}
    for split in SPLITS:
        if split not in splits:
            raise ValueError(f"splits: missing the {split!r} list (expected keys {SPLITS})")
        unknown = set(splits[split]) - names
        if unknown:
            raise ValueError(f"splits[{split!r}]: names not among the motions: {sorted(unknown)[:5]}")
    with lock(root, "root"), staged([temp_path(root, folder=True), temp_path(root.with_name(root.name + "-old"), folder=True)],
                                    what="root") as (tmp, old):
        root.parent.mkdir(parents=True, exist_ok=True)
        sweep(root.parent)  # first: it puts back a dataset whose writer stopped between its renames
        check_target(root, overwrite)  # again, now that no other writer can fill it
        tmp.mkdir()
        _fill(tmp, motions, splits, {"written_by": "humous_lite"} if config is None else config)
        _replace(root, tmp, old, overwrite)
    return root


def _replace(root: Path, tmp: Path, old: Path, overwrite: bool):
    """Rename the complete ``tmp`` onto ``root``; the old folder goes to ``old`` (removed by the staging).

    A file the user saved in ``root`` during the fill is found by the check right before the first rename,
    or, saved during it, in ``old`` right after it: then ``old`` goes back (or, if ``root`` is there again, is
    kept and named) and nothing is deleted. Until ``tmp`` is in place, an error, SIGTERM or (after a kill) the
    next sweep puts ``old`` back onto ``root`` (see :func:`~humous_lite.atomic.hold_previous`)."""
    if os.path.lexists(root):
        check_target(root, overwrite)  # again: the fill takes long, and whatever is added meanwhile is the user's
        hold_previous(old, root)
        os.replace(root, old)  # the old folder goes only once the new one is complete
        try:
            foreign = _strangers(old)
        except UnsafeFileError as e:
            foreign = [e.path.relative_to(old).as_posix()]
        if foreign:
            where = root if restore_previous(old) else old
            raise DatasetTargetError(f"root: {root} got files humous_lite did not write while it was being replaced: "
                                     f"{foreign}; nothing was replaced or deleted (they are in {where}); move them "
                                     "away or choose a new folder")
    os.replace(tmp, root)  # if this fails, the staging puts the old folder back
    if os.path.lexists(old):
        previous_superseded(old)


# ------------------------------------------------------------------------------------------ reading
class DatasetFormatError(ValueError):
    """A HumanML3D folder or one of its files is missing or malformed."""


@dataclass
class Annotation:
    caption: str
    tokens: list
    start: float
    end: float


@dataclass
class Entry:
    """One loadable clip: a whole motion or a sub-clip cut by an annotation's start/end."""

    name: str
    source: str
    features: np.ndarray
    annotations: list = field(default_factory=list)


def parse_text_file(path) -> list[Annotation]:
    """Annotations of a ``texts/<id>.txt`` file; NaN times become 0 (HumanML3D's rule), negative ones and
    ones beyond :data:`MAX_SECONDS` are refused."""
    path = Path(path)
    out = []
    for lineno, line in enumerate(_read_text(path).splitlines(), 1):
        if not line.strip():
            continue
        parts = line.strip().split("#")
        if len(parts) != 4:
            raise DatasetFormatError(f"{path}:{lineno}: expected 'caption#tokens#start#end' (4 fields), got {len(parts)} fields: {line!r}")
        caption, tokens, start, end = parts
        try:
            s, e = float(start), float(end)
        except ValueError:
            raise DatasetFormatError(f"{path}:{lineno}: start/end must be numbers, got {start!r} and {end!r}") from None
        s, e = (0.0 if np.isnan(s) else s), (0.0 if np.isnan(e) else e)
        if not (0 <= s <= MAX_SECONDS and 0 <= e <= MAX_SECONDS):  # -5#-1 would cut from the end
            raise DatasetFormatError(f"{path}:{lineno}: start/end: expected seconds >= 0 and at most {MAX_SECONDS:.0f} "
                                     f"(0#0 for the whole clip), got {start!r} and {end!r}")
        out.append(Annotation(caption, tokens.split(" ") if tokens else [], s, e))
    if not out:
        raise DatasetFormatError(f"{path}: no annotation lines")
    return out


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise DatasetFormatError(f"{path}: expected UTF-8 text, got undecodable bytes at offset {e.start}") from None


def _load_npy(path: Path) -> np.ndarray:
    """A numeric array from ``path``; a corrupt, pickled or non-numeric file is refused by name."""
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise DatasetFormatError(f"{path}: expected a numeric .npy array, got an unreadable file ({e})") from None
    if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "fiu":
        raise DatasetFormatError(f"{path}: expected a numeric .npy array, got {type(arr).__name__} {getattr(arr, 'dtype', '')}")
    return arr


def load_features(path: Path) -> np.ndarray:
    """A clip's feature array ``(frames, width)`` from ``new_joint_vecs/<id>.npy`` (refused by name when unreadable)."""
    if not Path(path).is_file():
        raise DatasetFormatError(f"{path}: not found")
    return _load_npy(Path(path))


def read_split(root, split: str) -> list[str]:
    root = Path(root)
    path = root / f"{split}.txt"
    if not path.is_file():
        raise DatasetFormatError(f"{path}: split file not found (expected one of train.txt, val.txt, test.txt, all.txt in {root})")
    names = [line.strip() for line in _read_text(path).splitlines() if line.strip()]
    seen, twice = set(), []
    for n in names:
        (twice.append(n) if n in seen else seen.add(n))
    if twice:  # a clip listed twice would be trained on twice as often
        raise DatasetFormatError(f"{path}: expected each id once, got {len(twice)} listed more than once: {sorted(set(twice))[:5]}")
    return names


def load_mean_std(root) -> tuple[np.ndarray, np.ndarray]:
    root = Path(root)
    out = []
    for name in ("Mean.npy", "Std.npy"):
        path = root / name
        if not path.is_file():
            raise DatasetFormatError(f"{path}: not found (every HumanML3D folder has Mean.npy and Std.npy)")
        arr = _load_npy(path)
        if arr.shape != (FEATURE_DIM,):
            raise DatasetFormatError(f"{path}: expected shape ({FEATURE_DIM},), got {arr.shape}")
        if not np.all(np.isfinite(arr)) or (name == "Std.npy" and not np.all(arr > 0)):
            raise DatasetFormatError(f"{path}: expected finite values{' > 0' if name == 'Std.npy' else ''}, got "
                                     f"{int((~np.isfinite(arr)).sum())} NaN or infinite, minimum {np.nanmin(arr) if np.isfinite(arr).any() else 'nan'}")
        out.append(arr.astype(np.float32))
    return out[0], out[1]


class DroppedClipsWarning(UserWarning):
    """Clips of a split left out because of their length (one summary per read)."""


def load_entries(root, split: str, min_length: int = 40, max_length: int = 200) -> list[Entry]:
    """Every clip of a split, sub-clips included, within ``[min_length, max_length)`` frames; the clips left
    out are reported in one :class:`DroppedClipsWarning` line (how many, and why)."""
    root = Path(root)
    dropped = {"short": 0, "long": 0}
    if not root.is_dir():
        raise DatasetFormatError(f"root: {root} is not a folder (expected a HumanML3D folder with new_joint_vecs/ and texts/)")
    entries: list[Entry] = []
    for name in read_split(root, split):
        vec_path = root / "new_joint_vecs" / f"{name}.npy"
        txt_path = root / "texts" / f"{name}.txt"
        if not vec_path.is_file():
            raise DatasetFormatError(f"{vec_path}: listed in {split}.txt but not found")
        if not txt_path.is_file():
            raise DatasetFormatError(f"{txt_path}: listed in {split}.txt but not found")
        feats = _load_npy(vec_path)
        if feats.ndim != 2 or feats.shape[1] != FEATURE_DIM:
            raise DatasetFormatError(f"{vec_path}: expected shape (frames, {FEATURE_DIM}), got {feats.shape}")
        if not np.all(np.isfinite(feats)):
            raise DatasetFormatError(f"{vec_path}: contains NaN or infinite values")
        whole = []
        for k, ann in enumerate(parse_text_file(txt_path)):
            if ann.start == 0.0 and ann.end == 0.0:
                whole.append(ann)
                continue
            sub = feats[int(ann.start * FPS):int(ann.end * FPS)]
            if _fits(len(sub), min_length, max_length, dropped):
                # HumanML3D names sub-clips with a random capital letter; we use a deterministic suffix
                entries.append(Entry(f"{name}_{k}", name, sub, [ann]))
        if whole and _fits(len(feats), min_length, max_length, dropped):
            entries.append(Entry(name, name, feats, whole))
    if dropped["short"] or dropped["long"]:
        warnings.warn(f"{root / f'{split}.txt'}: dropped {dropped['short'] + dropped['long']} clips "
                      f"({dropped['short']} shorter than {min_length} frames, {dropped['long']} of {max_length} frames "
                      f"or more); {len(entries)} kept", DroppedClipsWarning, stacklevel=2)
    return entries


def _fits(frames: int, min_length: int, max_length: int, dropped: dict) -> bool:
    """True for a clip within ``[min_length, max_length)``; otherwise counts why it is left out."""
    if frames < min_length:
        dropped["short"] += 1
    elif frames >= max_length:
        dropped["long"] += 1
    return min_length <= frames < max_length


class HumanML3D(Dataset):
    """Text-motion pairs from a HumanML3D folder (real or synthetic), for training and evaluation.

    Each item is a dict: ``motion (max_motion_length, 263)`` float32, normalised and zero-padded;
    ``length`` (real frames); ``mask (max_motion_length,)`` bool, True on real frames; ``caption``;
    ``tokens``; ``name``. Randomness (caption choice, crop) comes from a generator seeded with
    ``(seed, epoch, index)``: the same seed and epoch give the same items (see :meth:`set_epoch`).
    """

    def __init__(self, root, split: str = "train", max_motion_length: int = 196, unit_length: int = 4,
                 min_length: int = 40, max_length: int = 200, seed: int = 0, normalize: bool = True,
                 random_crop: bool = True):
        if not isinstance(root, (str, os.PathLike)):
            raise ValueError(f"root: expected a HumanML3D folder (a path), got {type(root).__name__}")
        if split not in ("train", "val", "test", "all"):
            raise ValueError(f"split: expected 'train', 'val', 'test' or 'all', got {split!r}")
        seed = as_int(seed, "seed", minimum=0)
        for name, flag in (("normalize", normalize), ("random_crop", random_crop)):
            if not isinstance(flag, (bool, np.bool_)):
                raise ValueError(f"{name}: expected True or False, got {flag!r}")
        unit_length = as_int(unit_length, "unit_length", minimum=1)
        max_motion_length = as_int(max_motion_length, "max_motion_length", minimum=unit_length)
        min_length = as_int(min_length, "min_length", minimum=1)
        max_length = as_int(max_length, "max_length", minimum=min_length + 1)
        self.root = Path(root)
        self.entries = load_entries(self.root, split, min_length, max_length)
        if not self.entries:
            raise DatasetFormatError(f"{self.root}/{split}.txt: no clip of {min_length} to {max_length - 1} frames")
        mean, std = load_mean_std(self.root)
        self.normalizer = Normalizer(mean, std)
        self.max_motion_length, self.unit_length = max_motion_length, unit_length
        self.seed, self.epoch, self.normalize, self.random_crop = seed, 0, bool(normalize), bool(random_crop)
        for e in self.entries:  # the extremes of each channel: where (x - mean) / std can overflow float32
            self._check_finite(e, np.stack([e.features.min(0), e.features.max(0)]))

    def _check_finite(self, entry: Entry, clip: np.ndarray):
        """Refuse a clip whose values, as the items give them (float32, normalised or not), are not finite."""
        with np.errstate(over="ignore", invalid="ignore"):
            out = (self.normalizer.normalize(clip) if self.normalize else clip).astype(np.float32)
        bad = np.argwhere(~np.isfinite(out))
        if len(bad):
            (f, c), path = bad[0], self.root / "new_joint_vecs" / f"{entry.source}.npy"
            if not self.normalize:
                raise DatasetFormatError(f"{path}: expected float32 features, got channel {c} = {clip[f, c]:.3g}, "
                                         f"which float32 cannot hold")
            raise DatasetFormatError(f"{path}: expected features that stay finite once normalised with "
                                     f"{self.root / 'Mean.npy'} and {self.root / 'Std.npy'}, got infinite values: "
                                     f"channel {c}, feature {clip[f, c]:.3g}, mean {self.normalizer.mean[c]:.3g}, "
                                     f"std {self.normalizer.std[c]:.3g}")

    def set_epoch(self, epoch: int):
        self.epoch = as_int(epoch, "epoch", minimum=0)

    def __len__(self):
        return len(self.entries)

    def __getitem__(self, index: int) -> dict:
        e = self.entries[index]
        rng = np.random.default_rng([self.seed, self.epoch, index])
        ann = e.annotations[int(rng.integers(len(e.annotations)))] if self.random_crop else e.annotations[0]
        feats = e.features
        n = min(len(feats), self.max_motion_length)
        units = n // self.unit_length
        if self.random_crop and rng.integers(3) == 2 and units > 1:  # HumanML3D: single, single, double
            units -= 1
        n = units * self.unit_length
        start = int(rng.integers(len(feats) - n + 1)) if self.random_crop else 0
        clip = feats[start:start + n]
        raw = clip
        with np.errstate(over="ignore", invalid="ignore"):
            if self.normalize:
                clip = self.normalizer.normalize(clip)
            motion = np.zeros((self.max_motion_length, FEATURE_DIM), dtype=np.float32)
            motion[:n] = clip
        if not np.isfinite(motion[:n]).all():  # the statistics were changed after loading
            self._check_finite(e, raw)
        mask = np.zeros(self.max_motion_length, dtype=bool)
        mask[:n] = True
        return {"motion": torch.from_numpy(motion), "length": n, "mask": torch.from_numpy(mask),
                "caption": ann.caption, "tokens": ann.tokens, "name": e.name}


def collate(batch: list[dict]) -> dict:
    """Batch items of :class:`HumanML3D` (tokens stay a list of lists)."""
    return {
        "motion": torch.stack([b["motion"] for b in batch]),
        "length": torch.tensor([b["length"] for b in batch]),
        "mask": torch.stack([b["mask"] for b in batch]),
        "caption": [b["caption"] for b in batch],
        "tokens": [b["tokens"] for b in batch],
        "name": [b["name"] for b in batch],
    }
