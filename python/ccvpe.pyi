"""CCVPE cross-view pose estimation: where a ground image was taken in an aerial image, and which way it faces.

Conventions:
  * Images: numpy uint8 arrays in RGB order, (H, W) grey, (H, W, 3) RGB or (H, W, 4) RGBA (alpha dropped), any
    strides and size (order='bgr' for OpenCV arrays), PIL images, or image file paths. Resizing to the network's
    input (Pillow-exact bilinear, as the reference) happens inside.
  * Pixel coordinates (u, v) are in the original aerial image: u right, v down, (0, 0) the top-left corner of the
    top-left pixel.
  * Headings are degrees clockwise from aerial-image up, of the ground image's centre, in [0, 360).
  * Maps are 512 x 512 cells (row down, col right) over the aerial image.
  * Errors: ccvpe.Error (a RuntimeError) with the library's message; TypeError for a wrong dtype or argument type;
    ValueError for a wrong shape or option.
"""
import os
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

# Bits of Estimate.flags: numerical hazards an estimate met (its numbers stay finite).
ZERO_NORM_MATCHING: int  # a matching window or ground descriptor of zero norm: cosine taken as 0
TIED_MAXIMUM: int  # several cells share the top logit; the first (row-major) is reported
SATURATED_HEATMAP: int  # the arg-max cell holds all the mass

Path = Union[str, bytes, os.PathLike]
# uint8 (H, W), (H, W, 3) or (H, W, 4); a PIL image; or a file.
ImageLike = Union[npt.NDArray[np.uint8], "PIL.Image.Image", Path]  # noqa: F821

class Error(RuntimeError):
    """What the library refuses: missing or broken files, bad geo-references, options the model cannot serve."""

class GeoPose:
    """Where a pixel is on Earth (WGS 84)."""
    @property
    def lat(self) -> float: ...
    @property
    def lon(self) -> float:
        """degrees, in [-180, 180)"""
    @property
    def utm_zone(self) -> int:
        """UTM zone of the point (0 = UPS); for a world file, the file's own zone"""
    @property
    def northern(self) -> bool: ...
    @property
    def easting(self) -> float: ...
    @property
    def northing(self) -> float: ...
    @property
    def heading_true_deg(self) -> float:
        """heading clockwise from true north, [0, 360)"""
    @property
    def metres_per_pixel(self) -> float:
        """ground size of an aerial pixel at the point"""

class Uncertainty:
    """Spread of the probability map around the arg-max cell."""
    @property
    def cov_xy_m2(self) -> Tuple[Tuple[float, float], Tuple[float, float]]:
        """2 x 2 second moments around the cell, m^2, image axes x right, y down"""
    @property
    def radius95_m(self) -> float:
        """radius around the cell holding 95% of the mass, metres"""

class Crop:
    """The window of the map that served as the aerial image, in map pixels."""
    @property
    def x(self) -> int: ...
    @property
    def y(self) -> int: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def shifted(self) -> bool:
        """moved to stay inside the map (the fix is off the crop's centre)"""

class Mode:
    """One hypothesis: a mode of the probability map (as `ccvpe estimate --top-k`)."""
    @property
    def rank(self) -> int:
        """1 = the arg-max"""
    @property
    def row(self) -> int: ...
    @property
    def col(self) -> int: ...
    @property
    def u(self) -> float:
        """the cell's centre, aerial pixels"""
    @property
    def v(self) -> float: ...
    @property
    def probability(self) -> float: ...
    @property
    def mass(self) -> float:
        """probability within nms_radius_m of the cell, each cell counted for one mode"""
    @property
    def heading_deg(self) -> float:
        """clockwise from aerial up, [0, 360)"""
    @property
    def native_angle_deg(self) -> float: ...
    @property
    def u_refined(self) -> Optional[float]:
        """sub-cell position with refine=True, else None"""
    @property
    def v_refined(self) -> Optional[float]: ...
    @property
    def geo(self) -> Optional[GeoPose]: ...

class Estimate:
    """The result of Model.estimate: the pose, its hypotheses and the maps it was read from."""
    @property
    def u(self) -> float:
        """the arg-max cell's centre in the aerial image, pixels, x right"""
    @property
    def v(self) -> float:
        """... y down"""
    @property
    def heading_deg(self) -> float:
        """heading of the ground image's centre, degrees clockwise from aerial up, [0, 360)"""
    @property
    def native_angle_deg(self) -> float:
        """atan2(sin, cos) of the orientation field at the cell, [0, 360)"""
    @property
    def probability(self) -> float:
        """heatmap value at the cell"""
    @property
    def row(self) -> int:
        """arg-max cell of the 512 x 512 heatmap (first in row-major order on ties)"""
    @property
    def col(self) -> int: ...
    @property
    def confidence(self) -> float:
        """probability mass within confidence_radius_m of the cell"""
    @property
    def confidence_radius_m(self) -> float: ...
    @property
    def metres_per_cell(self) -> float:
        """from the geo-reference where one is given, else the model family's"""
    @property
    def uncertainty(self) -> Optional[Uncertainty]: ...
    @property
    def u_refined(self) -> Optional[float]:
        """sub-cell position of the arg-max with refine=True, else None"""
    @property
    def v_refined(self) -> Optional[float]: ...
    @property
    def modes(self) -> List[Mode]:
        """at most top_k, highest first; modes[0] is the arg-max cell"""
    @property
    def geo(self) -> Optional[GeoPose]:
        """pose of (u, v, heading_deg) on Earth with a geo-reference, else None"""
    @property
    def geo_reference(self) -> Optional[str]: ...
    @property
    def map_u(self) -> Optional[float]:
        """with map=: the position in the map's pixels"""
    @property
    def map_v(self) -> Optional[float]: ...
    @property
    def crop(self) -> Optional[Crop]: ...
    @property
    def aerial_width(self) -> int:
        """size of the aerial image (or map crop), pixels"""
    @property
    def aerial_height(self) -> int: ...
    @property
    def flags(self) -> int:
        """numerical hazards met: ZERO_NORM_MATCHING | TIED_MAXIMUM | SATURATED_HEATMAP bits; 0 normally"""
    @property
    def warnings(self) -> List[str]: ...
    @property
    def logits(self) -> npt.NDArray[np.float32]:
        """(512, 512), before softmax"""
    @property
    def heatmap(self) -> npt.NDArray[np.float32]:
        """(512, 512), softmax of the logits (sums to 1)"""
    @property
    def orientation(self) -> npt.NDArray[np.float32]:
        """(512, 512, 2): cos, sin of the native angle"""
    @property
    def scores(self) -> List[npt.NDArray[np.float32]]:
        """with scores=True: the six matching volumes (N, N, R), N = 8 ... 256; else []"""
    def to_dict(self) -> Dict[str, Any]:
        """The `ccvpe estimate --json` object, key for key and bit for bit, without the input file names."""

class AerialEncoding:
    """An aerial image encoded once (Model.encode_aerial); pass it to Model.estimate as `aerial`."""
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...

class Model:
    """A converted CCVPE weight file. Immutable: one Model can serve several threads at once."""
    def __init__(self, path: Path, cache_dir: Optional[Path] = None) -> None:
        """Loads a .ccvpe file (tools/ccvpe-convert); ccvpe.Error when it is missing or broken.
        cache_dir: a directory for the packed-weights cache (faster loads after the first)."""
    @property
    def family(self) -> str:
        """'vigor', 'kitti' or 'oxford'"""
    @property
    def ground_size(self) -> Tuple[int, int]:
        """(height, width) of the ground network input"""
    @property
    def aerial_size(self) -> int: ...
    @property
    def orientations(self) -> int: ...
    @property
    def circular(self) -> bool: ...
    @property
    def metres_per_pixel(self) -> float:
        """the family's ground size of a 512-grid cell, metres"""
    def heading_convention(self, fov: float = 360.0) -> Tuple[float, float]:
        """(sign, offset_deg) of this model's maps for Tracker.update: heading = sign * native angle + offset_deg."""
    def estimate(
        self,
        ground: ImageLike,
        aerial: Union[ImageLike, AerialEncoding, None] = None,
        *,
        order: str = "rgb",
        fov: Optional[float] = None,
        crop_fov: Optional[float] = None,
        heading_prior: Optional[float] = None,
        prior_halfwidth: Optional[float] = None,
        threads: int = 1,
        top_k: int = 3,
        nms_radius_m: float = 5.0,
        confidence_radius_m: float = 3.0,
        refine: bool = False,
        scores: bool = False,
        geo_tile: Union[str, Sequence[float], None] = None,
        world_file: Optional[Path] = None,
        utm_zone: Optional[str] = None,
        map: Optional[ImageLike] = None,
        gnss: Union[str, Sequence[float], None] = None,
        map_crs: Optional[str] = None,
        enu_origin: Union[str, Sequence[float], None] = None,
        aerial_heading: Optional[float] = None,
    ) -> Estimate:
        """The pose of the ground image in the aerial image, as `ccvpe estimate` computes it.

        ground, aerial: images (see the module's conventions) or file paths; aerial may be an AerialEncoding of
            this Model. order: 'rgb' or 'bgr' for 3- and 4-channel arrays.
        fov: VIGOR: the ground image shows only this many degrees (1 .. 360).
        crop_fov: VIGOR: crop a panorama to its first F degrees (reference evaluation).
        heading_prior, prior_halfwidth: known heading (clockwise from aerial up) +- half-width (0 .. 180).
        threads: threads for this estimate (1 .. 256).
        top_k, nms_radius_m: up to top_k modes at least nms_radius_m apart (Estimate.modes).
        confidence_radius_m: Estimate.confidence is the mass within this radius of the arg-max.
        refine: sub-cell positions (u_refined, v_refined).
        scores: also return the six matching volumes.
        geo_tile: the aerial image (or map) is a Web-Mercator tile, 'LAT,LON,ZOOM[,SCALE]' or a tuple.
        world_file, utm_zone: ... a north-up UTM orthophoto with this world file, in this zone ('32N').
        map, gnss: instead of aerial, cut the aerial image from this map around gnss (lat, lon), as `ccvpe estimate
            --map` does: an array or path with geo_tile / world_file, or the path of any GDAL raster (map_crs: the
            CRS of one without).
        enu_origin: the enu block's frame, a local tangent plane at (lat, lon[, h]) (default: UTM).

        The GIL is released while it runs. Raises TypeError, ValueError, ccvpe.Error.
        """
    def encode_aerial(self, aerial: ImageLike, *, order: str = "rgb", threads: int = 1) -> AerialEncoding:
        """Runs the aerial encoder once, for estimate(ground, encoding) with many ground images."""

def default_weight_cache_dir() -> str:
    """The CLI's packed-weights cache directory ($CCVPE_WEIGHT_CACHE, else ~/.cache/ccvpe); '' = none."""

def tracker_option_names() -> List[str]:
    """The keyword arguments Tracker takes: the fields of ccvpe::TrackerOptions (include/ccvpe/tracking.hpp)."""

class Hypothesis:
    """A mode of the tracker's particle cloud: x, y (metres, x right, y down) and heading_deg (clockwise
    from up) are its particles' weighted and circular means, weight its share of the cloud's weight,
    covariance (3, 3) over (x m, y m, heading rad clockwise) about them."""
    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...
    @property
    def heading_deg(self) -> float: ...
    @property
    def weight(self) -> float: ...
    @property
    def covariance(self) -> npt.NDArray[np.float64]: ...

class TrackState:
    """The tracker's estimate after its last update."""
    @property
    def covariance(self) -> npt.NDArray[np.float64]:
        """(3, 3) error covariance of (x, y, heading) over (x m, y m, heading rad clockwise)"""
    @property
    def hypotheses(self) -> List[Hypothesis]:
        """the cloud's modes, heaviest first"""
    @property
    def hypothesis(self) -> int:
        """index in hypotheses of the estimate's own, -1 when it is not among them"""
    @property
    def initialized(self) -> bool: ...
    @property
    def x(self) -> float:
        """the estimate (the particles' weighted geometric median), metres, x right"""
    @property
    def y(self) -> float:
        """... y down"""
    @property
    def heading_deg(self) -> float:
        """clockwise from up, [0, 360)"""
    @property
    def mass(self) -> float:
        """weight within estimate_radius_m of (x, y)"""
    @property
    def std_m(self) -> float:
        """RMS distance of the particles from (x, y)"""
    @property
    def heading_std_deg(self) -> float: ...
    @property
    def mean_x(self) -> float: ...
    @property
    def mean_y(self) -> float: ...
    @property
    def vx(self) -> float:
        """mean velocity, m/s"""
    @property
    def vy(self) -> float: ...
    @property
    def effective_particles(self) -> float: ...
    @property
    def evidence(self) -> float:
        """the last map's mean likelihood ratio at the particles"""
    @property
    def reinitialized(self) -> bool: ...
    @property
    def injected(self) -> float:
        """share of the particles the last map re-drew"""
    @property
    def status(self) -> str:
        """'tracking', 'uncertain' or 'lost' (the rule: tracking.hpp, Status)"""

class Tracker:
    """ccvpe::PoseTracker, as `ccvpe track` runs it: a particle filter over (x, y, heading) in a metric frame of
    your choosing (x right, y down, metres; headings clockwise from up). One Tracker per sequence, one thread at a
    time."""
    def __init__(self, **options: Union[int, float, bool, str]) -> None:
        """Any ccvpe::TrackerOptions field by name (tracker_option_names()), e.g. Tracker(particles=2048, seed=7,
        motion='planar'); ValueError names a bad option or value, TypeError a value of another type."""
    def predict(self, dt_s: float, odometry: Optional[Tuple[float, float, float]] = None) -> None:
        """dt_s >= 0 seconds on, by the motion model or by odometry (forward_m, right_m, yaw_deg clockwise) in the
        previous frame's vehicle frame; nothing before the first map."""
    def update(
        self,
        heatmap: npt.ArrayLike,
        orientation: npt.ArrayLike,
        *,
        x0: float,
        y0: float,
        cell_m: float,
        convention: Tuple[float, float],
    ) -> None:
        """One frame's maps: heatmap (N, M) probabilities (Estimate.heatmap), orientation (N, M, 2) cos, sin of the
        native angle (finite); cell (0, 0)'s top-left corner at (x0, y0) in the filter's frame, cells of cell_m
        metres (rows along +y); convention (sign, offset_deg) from Model.heading_convention()."""
    def update_fix(self, x_m: float, y_m: float, sigma_m: float) -> None:
        """A GNSS fix in the filter's frame with its standard deviation per axis; sigma_m 0 (unknown) is ignored."""
    def state(self) -> TrackState: ...
    @property
    def initialized(self) -> bool: ...
    @property
    def particles(self) -> npt.NDArray[np.float64]:
        """(P, 8), a copy: x, y, vx, vy, heading_deg, yaw_rate_dps, accel, weight"""

class FrameReport:
    """One frame of a Localizer."""
    def to_dict(self) -> Dict[str, Any]:
        """The POSES.jsonl object `ccvpe track` writes for the frame, without frame, line and ground."""
    @property
    def timestamp(self) -> float: ...
    @property
    def aerial_reused(self) -> bool: ...
    @property
    def state(self) -> TrackState:
        """the filter after this frame, in its metric frame"""
    @property
    def status(self) -> str: ...
    @property
    def lat(self) -> float:
        """the filtered pose, degrees WGS 84"""
    @property
    def lon(self) -> float: ...
    @property
    def heading_true_deg(self) -> float: ...
    @property
    def estimate_s(self) -> float:
        """wall time of the crop and the estimate"""
    @property
    def filter_s(self) -> float:
        """wall time of the filter and the report"""

class Localizer:
    """The vehicle loop of `ccvpe track` (ccvpe::Localizer): per frame the aerial crop of a map around the fix, the
    estimate, the filter and the poses in every frame. One per stream; a bad frame raises and changes nothing."""
    def __init__(
        self,
        model: Model,
        map: ImageLike,
        *,
        world_file: Optional[Path] = None,
        utm_zone: Optional[str] = None,
        geo_tile: Union[str, Sequence[float], None] = None,
        map_crs: Optional[str] = None,
        enu_origin: Union[str, Sequence[float], None] = None,
        threads: int = 1,
        fix_sigma_m: float = 5.0,
        recrop_m: float = 0.0,
        confidence_radius_m: float = 3.0,
        fix_measurement: bool = True,
        order: str = "rgb",
        align_aerial: bool = True,
        **tracker_options: Union[int, float, bool, str],
    ) -> None: ...
    def step(
        self,
        ground: ImageLike,
        timestamp: float,
        lat: float,
        lon: float,
        *,
        fix_sigma_m: Optional[float] = None,
        odometry: Optional[Tuple[float, float, float]] = None,
        heading_prior: Optional[float] = None,
        prior_halfwidth: Optional[float] = None,
        truth: Optional[Sequence[float]] = None,
        order: str = "rgb",
    ) -> FrameReport:
        """One frame (heading_prior clockwise from TRUE north; truth (lat, lon[, heading_deg]) only for errors)."""
    @property
    def frames(self) -> int: ...
    @property
    def encodings(self) -> int: ...
    @property
    def reused(self) -> int: ...

def read_image(path: Path) -> npt.NDArray[np.uint8]:
    """The file decoded as the library decodes it: uint8 (H, W, 3), RGB; ccvpe.Error naming the file on failure."""

# ---- weight files and UTM (tools/ccvpe-convert and tools/ccvpe-lists use these when the module imports)

def expected_tensors(family: str) -> List[Tuple[str, Tuple[int, ...], str]]:
    """The tensors a weight file of the family holds, in file order: (name, shape, 'float32')."""

def write_weight_file(
    path: Path,
    metadata: Sequence[Tuple[str, str, Any]],
    tensors: Sequence[Tuple[str, Sequence[int], Any]],
    dtype: str = "f32",
) -> int:
    """Writes a weight file atomically; metadata (key, type name, value), tensors (name, shape, little-endian
    float32 buffer), dtype 'f32' or 'f16'. Returns the file's size. ValueError names a NaN / Inf or a value
    outside the float16 range; ccvpe.Error a file that cannot be written."""

class UtmZone:
    """A hemisphere-qualified UTM zone."""
    def __init__(self, zone: int, northern: bool) -> None: ...
    @property
    def zone(self) -> int:
        """1 .. 60"""
    @property
    def northern(self) -> bool:
        """the hemisphere (southern: 10 000 km false northing)"""

class UtmLatLon:
    """A UTM point on WGS 84."""
    @property
    def lat(self) -> float:
        """latitude, degrees"""
    @property
    def lon(self) -> float:
        """longitude, degrees, in [-180, 180]"""
    @property
    def convergence_deg(self) -> float:
        """Bearing of grid north clockwise from true north: heading_true = heading_grid + this."""
    @property
    def scale(self) -> float:
        """Point scale: grid metres per ground metre."""

def utm_reverse(zone: UtmZone, easting: float, northing: float) -> UtmLatLon:
    """UTM (500 km false easting; 10 000 km false northing in the south) to WGS 84, with GeographicLib."""
