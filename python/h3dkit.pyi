"""h3dkit: HumanML3D motion and its NAO mapping on numpy arrays (docs/python.md).

The functions are h3dkit's libraries, the same code the ``h3d`` commands run, with nothing of
their own but the conversion of arguments:

- Arrays in: any float dtype (float16/32/64), any strides or byte order (Fortran order, slices,
  views); values are read as float64 as the commands read a file. Integer, complex or object
  arrays raise TypeError.
- Arrays out: float32 C-order arrays, bit for bit what the matching command writes.
- Batches: a list (or tuple) of clips gives a list of results; an (N, T, ...) array with
  ``lengths=`` (clip i is its first lengths[i] frames; default: all T) gives an (N, T', ...)
  array, zero past each clip's frames. Batches run on ``threads`` threads (0 = all cores) with
  the GIL released; so do single clips.
- Errors: ValueError for bad shapes and values (NaN, infinity, too few frames, bad options) with
  the library's message ("clip 3: contains NaN (first at frame 17)" in a batch); OSError for files
  (missing, damaged, a model that cannot be loaded); the library's warnings (implausible decoded
  motion, angles outside the limits, ...) as UserWarning.
"""

from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np

Array = np.ndarray
Clips = Union[Array, Sequence[Array]]

__version__: str
#: False in a build without the mapper (the sanitizer build): then limb_spec, fk, map, npr and
#: export are absent.
has_mapper: bool

# --- HumanML3D (converters) ------------------------------------------------------------------------

def decode(features: Clips, denorm: Optional[Tuple[Array, Array]] = None,
           lengths: Optional[Sequence[int]] = None, threads: int = 0) -> Union[Array, List[Array]]:
    """(T, 263) features -> (T, 22, 3) float32 joint positions, m, Y up (``h3d convert``).

    Any 12J-1 width decodes J joints. ``denorm=(mean, std)``: features normalised by that pair
    (HumanML3D's Mean.npy/Std.npy, or a generator's t2m pair) are denormalised first. Batched:
    (N, T, 263) with lengths -> (N, T, 22, 3), or a list."""

def encode(joints: Clips, fix: Sequence[str] = (), lengths: Optional[Sequence[int]] = None,
           threads: int = 0) -> Union[Array, List[Array]]:
    """(T, 22, 3) (or (T, 66)) joints -> (T-1, 263) float32 features (``h3d convert --to
    features``), the reference encoder's quirks included. ``fix``: "ik-hips", "first-root" correct
    one each (``--fix``). Batched: (N, T, 22, 3) with lengths -> (N, T-1, 263), or a list."""

def mirror(motion: Clips, lengths: Optional[Sequence[int]] = None,
           threads: int = 0) -> Union[Array, List[Array]]:
    """The mirrored clip (x negated, left and right swapped; ``h3d convert --mirror``): joints ->
    (T, 22, 3) joints; features -> the mirrored clip's (T-1, 263) features (decoded, mirrored,
    encoded, as the command does)."""

def smooth(motion: Clips, sigma: float, lengths: Optional[Sequence[int]] = None,
           threads: int = 0) -> Union[Array, List[Array]]:
    """Joints smoothed along time by a Gaussian of ``sigma`` frames, mode 'nearest' (scipy's
    gaussian_filter1d; ``h3d convert --smooth``): (T, 22, 3) joints (features are decoded first)
    -> (T, 22, 3) float32."""

def read_npy(path: str) -> Array:
    """A .npy file through h3dkit's reader (formats 1-3, any byte order, C or Fortran order; every
    size checked against the file): float16/32 -> float32, float64 -> float64, integers -> int64,
    bool -> bool. OSError naming the file when it is missing or damaged."""

class Corpus:
    """The clips of a HumanML3D root (new_joint_vecs/, new_joints/, texts/) in a split.

    ``ids``: ROOT/SPLIT.txt, or for "all" without all.txt the .npy files' names. ``corpus[i]`` /
    ``corpus.get(id)`` / iteration read a clip: a dict with "id", "features" ((T, 263) float32 or
    None), "joints" ((T, 22, 3) float32 or None) and "captions" (a list of {"text", "tokens":
    [(word, pos)], "start", "end"}). Each file gets the corpus check's tests (shape, empty, NaN,
    infinity); a missing or damaged one raises OSError naming it."""

    def __init__(self, root: str, split: str = "all") -> None: ...
    def __len__(self) -> int: ...
    def __getitem__(self, index: int) -> Dict[str, Any]: ...
    def __iter__(self) -> Iterator[Dict[str, Any]]: ...
    def get(self, id: str) -> Dict[str, Any]: ...
    def check(self, threads: int = 0) -> Dict[str, Any]:
        """``h3d corpus check`` of the whole tree: counts and findings (as its --json)."""
    @property
    def ids(self) -> List[str]: ...
    @property
    def root(self) -> str: ...
    @property
    def split(self) -> str: ...

# --- NAO (mapper, validate) ------------------------------------------------------------------------

def limb_spec(motion: Clips, mode: str = "heading", lengths: Optional[Sequence[int]] = None,
              threads: int = 0) -> Union[Array, List[Array]]:
    """The human limb specification (``h3d spec``): (T, 22, 3) joints or (T, 263) features ->
    (T, 4, 7) float32, rows [left arm, right arm, left leg, right leg] x [px, py, pz, qw, qx, qy,
    qz] in the robot axes. ``mode``: "heading" (default), "paper" (the seed's), "robust"."""

def fk(angles: Clips, hand: str = "seed", urdf: str = "", lengths: Optional[Sequence[int]] = None,
       threads: int = 0) -> Union[Array, List[Array]]:
    """The robot's limb specification of (T, 21) NAO joint angles, rad, docs/nao.md's order
    (``h3d fk``) -> (T, 4, 7) float32. Angles outside the limits: a UserWarning (not clamped)."""

def map(motion: Clips, method: str = "net", model: Optional[str] = None, refine: int = 0,
        mode: Optional[str] = None, summary: bool = False, hand: str = "seed", urdf: str = "",
        lengths: Optional[Sequence[int]] = None, threads: int = 0) -> Any:
    """Human motion -> (T, 21) float32 NAO joint angles within the limits (``h3d map``; its
    defaults: collision term, smoothing, the network's collision guard).

    ``motion``: (T, 22, 3) joints, (T, 263) features or (T, 4, 7) limb specifications, told apart
    by shape. ``method``: "net" (the angle signal network; ``model``: None/"default", "fast" or an
    .npz), "nlopt" or "ceres" (the IK). ``refine``: IK evaluations per frame after the network.
    ``mode``: the limb specification (default: the network's training mode, else "heading").
    ``summary=True``: returns (angles, summary), the summary being the .ik.json as a dict (a list
    of them for a batch)."""

def npr(joints: Array, angles: Array, mode: str = "heading", collisions: bool = True,
        hand: str = "seed", urdf: str = "") -> Dict[str, Any]:
    """The mapping-quality figures of one clip (``h3d report``'s per-clip summary in
    metrics.json): "npr" (the seed's mean NPR and its per-limb errors), "npr_max", "limbs",
    "joints", "hip", "self_collision", "human", ... ``joints``: (T, 22, 3) joints or (T, 263)
    features; ``angles``: (T, 21)."""

def export(angles: Array, format: str = "npy", rate_ms: float = 12.0, blend_s: float = 3.0,
           fps: float = 20.0, interp: str = "pchip", speed_limits: str = "strictest",
           hand: str = "seed", urdf: str = "") -> Union[Array, str]:
    """A controller clip (``h3d export``): (T, 21) angles (or (T, 26) in NAOqi's order) at ``fps``
    -> rows every ``rate_ms`` of NAOqi's 26 joints, within the limits and speed limits, blended
    from and back to the default pose over ``blend_s``. format "npy": the (rows, 26) float32
    array; "csv", "json", "naoqi", "ros2": the file's text."""
