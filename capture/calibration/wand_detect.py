"""Find the calibration wand's tip cube in one depth image.

The wand is a small cube (5 cm) on the end of a thin stick (1 cm). Seen from 1.5-3.5 m a
Kinect v2 pixel covers 4-10 mm, so the cube is a compact blob of 5-12 pixels across while
the stick is a line 1-3 pixels wide. The detector:

1. subtracts the saved empty-room frame (a pixel is foreground when it returns more than
   :data:`BACKGROUND_MARGIN_M` in front of the background, or where the background had no
   return);
2. labels 8-connected foreground components and opens each with a square slightly wider
   than the stick's image at the component's depth: the stick (and single-pixel noise)
   goes, the cube stays;
3. keeps the blobs whose pixel count and size fit a cube at their depth; none, or more
   than one, gives ``None`` (an ambiguous frame is better skipped than guessed);
4. drops flying pixels: a pixel is used only if it agrees in depth with its foreground
   8-neighbours (see :data:`NEIGHBOUR_AGREEMENT_M`);
5. averages the surface points and pushes the mean back along the viewing ray by the
   expected depth of the visible surface's centroid in front of the cube's centre
   (:data:`CUBE_SURFACE_TO_CENTRE_FACTOR`);
6. refines the distance along that ray by fitting the cube's visible faces
   (:func:`fit_cube_centre`); the ray itself stays the surface mean's.

Why step 6: the offset of step 5 assumes every pixel of the visible surface is kept, but at
5-12 pixels across the cube loses much of its rim (mixed pixels, missing returns at grazing
faces, the opening's corners). The rim is the farthest part of the visible surface, so the
remaining mean sits nearer the sensor: about 5 mm in simulation, the same sign in every
frame and for every sensor, which a calibration between facing sensors doubles. Fitting
planes to the faces that are seen does not depend on how much of the rim is lost (under
0.5 mm of bias in simulation).

Only the foreground pixels and small windows around them are processed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage
from scipy.spatial.transform import Rotation

from capture.arrays import BoolArray, FloatArray
from capture.frames import Intrinsics

# --- the wand (the physical tool this detector is built for) ------------------------------
# The paper's wand, a small cube at the tip of a stick of about 50 cm (docs/simulator.md): a 5 cm
# cube on a 1 cm dowel.
WAND_CUBE_EDGE_M = 0.05
WAND_STICK_DIAMETER_M = 0.01

# --- foreground ----------------------------------------------------------------------------
# t_B of the paper. The wand is waved at least ~0.5 m in front of any wall or floor, and
# head-on depth noise is under 1 cm (4 sigma) even at 4.5 m, so 10 cm separates the two. The
# floor far away, seen at grazing incidence, is noisier and leaves scattered single pixels;
# the size filters below drop them.
BACKGROUND_MARGIN_M = 0.10

# --- removing the stick --------------------------------------------------------------------
# The opening square is the smallest odd width at least the stick's image width plus this
# many pixels: one for the stick covering parts of two pixel columns, and its image wanders
# by about a pixel of lateral noise. At 2.5 m the stick is 1.5 px wide -> 3x3; at 1.5 m it is
# 2.4 px -> 5x5, while the cube is still 12 px across there.
STICK_OPENING_MARGIN_PX = 1.0
MIN_OPENING_PX = 3  # never less than 3x3 (it also removes single noisy pixels)
# The stick's width is taken at this percentile of the component's depth (its near part: a
# stick pointing at the sensor is up to 0.5 m nearer than the cube, so wider in the image).
NEAR_DEPTH_PERCENTILE = 5.0

# --- plausible cube blobs ------------------------------------------------------------------
# The cube's projected area is a^2 (|dx| + |dy| + |dz|) (f/z)^2 for a view direction d: 1x
# (face-on) to sqrt(3) x (corner-on) the face-on area A0 = (a f / z)^2. The opening trims
# corners and the silhouette loses edge pixels to mixed and shifted pixels, so a real cube
# keeps more than ~45% of A0; a pixel of lateral noise around a corner-on cube adds at most
# ~0.6 A0 at 3.5 m. Blobs outside these shares of A0 are not the cube.
MIN_AREA_SHARE = 0.45
MAX_AREA_SHARE = 2.6
# The blob's bounding box spans at most a sqrt(3) (f / z) pixels, plus this much for
# pixelisation and lateral noise.
BOX_MARGIN_PX = 3.0
# Fewer used pixels than this and the mean is too noisy to be worth a sample (a cube at
# 3.5 m, the far side of the wand's volume from a sensor 2.5 m out, keeps 13-21).
MIN_USED_PIXELS = 6
# Used pixels deeper or nearer than this share of the edge from the blob's median depth are
# dropped: the visible surface spans from 0 (face-on) to ~1.15 a (corner-on) in depth, and
# the median lies inside that span, so one edge length keeps every real surface pixel.
DEPTH_BAND_SHARE = 1.0

# --- flying pixels -------------------------------------------------------------------------
# t_N of the paper. A pixel is kept when its depth lies within this distance of the median
# of its foreground 8-neighbours, and it has at least MIN_AGREEING_NEIGHBOURS of them (so an
# isolated pixel never passes). Across one pixel (<= 1 cm where the wand is used) a cube face
# changes depth by at most ~4 cm at 75 degrees of incidence and mostly by under 1.5 cm, while
# a mixed (flying) pixel at the cube's rim lies anywhere between the cube and a background
# metres behind it. The median of the foreground neighbours, rather than every neighbour,
# because the strict rule (every neighbour, background included, must agree) discards the
# whole rim plus every pixel next to a mixed one: half of a 7-pixel cube.
NEIGHBOUR_AGREEMENT_M = 0.03
MIN_AGREEING_NEIGHBOURS = 3

# --- from the visible surface's mean to the cube's centre ------------------------------------
# Seen along a unit direction d, a cube of edge a shows (up to) three faces; face k's image
# area is proportional to |d_k| and its centre lies a/2 in front of the cube's centre along
# its normal. The pixel-weighted mean of the visible surface is therefore
# (a/2) / (|dx| + |dy| + |dz|) in front of the centre along the ray: a/2 face-on,
# a / (2 sqrt 3) corner-on. The cube's orientation is not known, so the mean is pushed back
# by the expected value of that distance over uniformly random orientations:
# E[1 / |d|_1] for d uniform on the sphere, 0.6743 (4 million Monte Carlo samples; the
# spread is 0.075, i.e. +-1.9 mm for a 5 cm cube, the residual error of this step).
CUBE_SURFACE_TO_CENTRE_FACTOR = 0.6743

# --- the face fit --------------------------------------------------------------------------
# Fewest surface normals (pixels with all four direct neighbours used) to fit the faces.
# A cube at the far side of the volume (3.5 m) often has only 3-5; even then the fit's
# depth is far better than the plain mean's (in simulation: -0.2 mm of bias against -6 mm),
# because the points, not the normals, place the faces.
MIN_FIT_NORMALS = 3
# Starting orientations for fitting the cube's axes to the surface normals, drawn once with
# a fixed seed; the best fit of all is kept. The cube's 24 symmetries leave little of the
# rotation space to cover: in simulation 4 starts already give the same depth errors as 12
# or 48 but for the worst 5%, 12 match 48.
FIT_AXIS_STARTS = 12
FIT_AXIS_SEED = 20170601
FIT_AXIS_ITERATIONS = 8
# Point-to-face iterations (assign each point to the visible face it lies nearest, solve),
# at most; they stop once the centre moves by less than FIT_CONVERGED_M (a hundredth of
# the depth noise).
FIT_ITERATIONS = 8
FIT_CONVERGED_M = 2e-5
# Weights of the fit: each point's depth noise (Kinect v2 at 2-3 m, 2-3 mm) against a prior
# on the first estimate (its own error: ~2 mm spread plus the rim bias, 5 mm, so 1 cm is
# loose). The prior only decides directions no seen face constrains (a cube seen face-on
# fixes its centre along the ray but not across the face).
FIT_POINT_SIGMA_M = 0.003
FIT_PRIOR_SIGMA_M = 0.01
# Loose prior on the orientation found from the normals (about 30 degrees): it only holds
# the rotation about the normal of a cube seen face-on, which no point constrains.
FIT_ROTATION_PRIOR_RAD = 0.5
# Points farther than this from their face after the first solve are dropped (a root of the
# stick, a mixed pixel that agreed with its neighbours): ~4 sigma of the depth noise.
FIT_OUTLIER_M = 0.012
# A fit that moves the estimate by more than this share of the edge has gone wrong (it would
# put the centre outside the cube around the first estimate): the first estimate is kept.
FIT_MAX_SHIFT_SHARE = 0.5

# 8-connectivity for labelling (the stick and the cube touch diagonally at times).
_EIGHT_CONNECTED = np.ones((3, 3), dtype=bool)
# Pixels of context kept around each component's window (the opening and the neighbour test
# look one to two pixels outside it).
_WINDOW_PAD_PX = 3
_NEIGHBOUR_OFFSETS = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]
_AXIS_STARTS = Rotation.random(FIT_AXIS_STARTS, random_state=FIT_AXIS_SEED).as_matrix()


@dataclass(frozen=True, eq=False)
class TipDetection:
    """The wand's tip cube found in one depth image.

    ``tip_in_sensor``: ``(3,) float64`` estimated centre of the cube, Kinect camera space
    (metres); ``pixel_count``: surface pixels used; ``mean_depth_m``: their mean depth;
    ``surface_mean_in_sensor``: the plain mean of those surface points; ``face_fit``: whether
    the face fit set the distance along the ray (else it is the mean pushed back by the
    expected offset, :func:`expected_surface_offset_m`).
    """

    tip_in_sensor: FloatArray
    pixel_count: int
    mean_depth_m: float
    surface_mean_in_sensor: FloatArray
    face_fit: bool


def expected_surface_offset_m(cube_edge_m: float = WAND_CUBE_EDGE_M) -> float:
    """Expected distance (m) from the visible surface's mean to the cube centre, along the ray."""
    return 0.5 * cube_edge_m * CUBE_SURFACE_TO_CENTRE_FACTOR


def foreground_mask(
    depth_mm: npt.NDArray[np.uint16],
    background_mm: npt.NDArray[np.uint16],
    max_range_m: float,
) -> BoolArray:
    """Pixels with a return clearly in front of the empty room.

    Where the empty room had no return (beyond the sensor's range, over the walls) a return
    is foreground if it is clearly inside the range (near ``max_range_m`` returns flicker on
    and off with the noise); a single missing background pixel (a random dropout) is
    judged against the nearest of its 8 neighbours instead, so it does not light up.
    """
    depth = np.asarray(depth_mm)
    background = np.asarray(background_mm)
    if depth.shape != background.shape:
        raise ValueError(
            f"depth image {depth.shape} and background {background.shape} differ in size"
        )
    margin_mm = round(BACKGROUND_MARGIN_M * 1000.0)
    d = depth.astype(np.uint16, copy=False)
    b = background.astype(np.uint16, copy=False)
    # In uint16: depths are at most a few thousand mm, so d + margin cannot overflow.
    fg = (d > 0) & (d + np.uint16(margin_mm) < b)
    holes = np.flatnonzero((b == 0).ravel() & (d > 0).ravel())
    if holes.size:
        h, w = b.shape
        rows, cols = np.divmod(holes, w)
        around = np.stack(
            [
                b[np.clip(rows + dr, 0, h - 1), np.clip(cols + dc, 0, w - 1)]
                for dr, dc in _NEIGHBOUR_OFFSETS
            ]
        ).astype(np.int32)
        # The nearest background around a hole; none at all: the end of the range.
        nearest = np.where(around > 0, around, round(max_range_m * 1000.0)).min(axis=0)
        fg[rows, cols] = d[rows, cols].astype(np.int32) < nearest - margin_mm
    return np.asarray(fg)


def detect_wand_tip(
    depth_mm: npt.NDArray[np.uint16],
    background_mm: npt.NDArray[np.uint16],
    intrinsics: Intrinsics,
    cube_edge_m: float = WAND_CUBE_EDGE_M,
    stick_diameter_m: float = WAND_STICK_DIAMETER_M,
    face_fit: bool = True,
) -> TipDetection | None:
    """The wand's tip cube in one depth image, or ``None`` (no wand, or not one clear cube).

    ``depth_mm`` and ``background_mm`` are ``(H, W) uint16`` millimetres (0: no return), the
    latter the sensor's saved empty-room frame. ``face_fit=False`` stops at the mean pushed
    back by the expected offset (step 5 of the module's description).
    """
    depth = np.asarray(depth_mm)
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(
            f"depth image must be ({intrinsics.height}, {intrinsics.width}), got {depth.shape}"
        )
    candidates = cube_candidates(depth, background_mm, intrinsics, cube_edge_m, stick_diameter_m)
    if len(candidates) != 1:
        return None
    grid = candidates[0]
    points = grid[np.isfinite(grid[..., 0])]
    mean = points.mean(axis=0)
    ray = mean / np.linalg.norm(mean)
    first = mean + expected_surface_offset_m(cube_edge_m) * ray
    fitted = fit_cube_centre(grid, first, cube_edge_m) if face_fit else None
    # The surface mean lies on the centre's viewing ray (up to perspective over 5 cm) whatever
    # the orientation and however
    # much rim is lost (the loss is symmetric), and it averages every pixel: it gives the
    # ray. The face fit gives the distance along it.
    tip = first if fitted is None else float(fitted @ ray) * ray
    return TipDetection(
        tip_in_sensor=tip,
        pixel_count=int(points.shape[0]),
        mean_depth_m=float(mean[2]),
        surface_mean_in_sensor=mean,
        face_fit=fitted is not None,
    )


def cube_candidates(
    depth_mm: npt.NDArray[np.uint16],
    background_mm: npt.NDArray[np.uint16],
    intrinsics: Intrinsics,
    cube_edge_m: float = WAND_CUBE_EDGE_M,
    stick_diameter_m: float = WAND_STICK_DIAMETER_M,
) -> list[FloatArray]:
    """Every blob that could be the cube, as a window of camera-space points ``(h, w, 3)``
    (NaN at pixels not used: outside the blob, or flying). Stops after two: one is a
    detection, two are ambiguous."""
    depth = np.asarray(depth_mm)
    fg = foreground_mask(depth, background_mm, intrinsics.max_range_m)
    rows = np.flatnonzero(fg.any(axis=1))
    if rows.size == 0:
        return []
    cols = np.flatnonzero(fg.any(axis=0))
    # Work only in the window holding the foreground (usually just the wand), with a margin
    # for the opening and the neighbour test.
    pad = _WINDOW_PAD_PX
    r0, c0 = max(int(rows[0]) - pad, 0), max(int(cols[0]) - pad, 0)
    r1 = min(int(rows[-1]) + 1 + pad, depth.shape[0])
    c1 = min(int(cols[-1]) + 1 + pad, depth.shape[1])
    fg_box = fg[r0:r1, c0:c1]
    z_box = depth[r0:r1, c0:c1].astype(np.float64) / 1000.0
    labels, count = ndimage.label(fg_box, structure=_EIGHT_CONNECTED)
    sizes = np.bincount(labels.ravel(), minlength=count + 1)
    focal = float(np.sqrt(intrinsics.fx * intrinsics.fy))
    # The smallest cube accepted is one at the far end of the range.
    smallest = MIN_AREA_SHARE * (cube_edge_m * focal / intrinsics.max_range_m) ** 2
    out: list[FloatArray] = []
    for index, found in enumerate(ndimage.find_objects(labels), start=1):
        if found is None or sizes[index] < smallest:
            continue
        window = (
            slice(max(found[0].start - pad, 0), found[0].stop + pad),
            slice(max(found[1].start - pad, 0), found[1].stop + pad),
        )
        blobs = _cube_blobs(
            z_box[window],
            fg_box[window],
            labels[window] == index,
            focal,
            cube_edge_m,
            stick_diameter_m,
        )
        for used in blobs:
            rr, cc = np.nonzero(used)
            z = z_box[window][rr, cc]
            rr = rr + r0 + window[0].start
            cc = cc + c0 + window[1].start
            grid = np.full((*used.shape, 3), np.nan)
            grid[used] = np.stack(
                [
                    (intrinsics.cx - cc) * z / intrinsics.fx,
                    (intrinsics.cy - rr) * z / intrinsics.fy,
                    z,
                ],
                axis=1,
            )
            out.append(grid)
        if len(out) > 1:
            break
    return out


def _cube_blobs(
    z: FloatArray,
    fg: BoolArray,
    component: BoolArray,
    focal: float,
    cube_edge_m: float,
    stick_diameter_m: float,
) -> list[BoolArray]:
    """The pixels to use of each cube-like blob in one foreground component (a window of
    depths ``z`` in metres, the foreground, and the component's own pixels)."""
    # The stick is widest in the image where it comes nearest the sensor.
    z_near = float(np.percentile(z[component], NEAR_DEPTH_PERCENTILE))
    stick_px = stick_diameter_m * focal / z_near
    width = max(MIN_OPENING_PX, int(np.ceil(stick_px + STICK_OPENING_MARGIN_PX)))
    width += 1 - width % 2  # odd, so the opening is centred
    opened = ndimage.binary_opening(component, structure=np.ones((width, width), dtype=bool))
    blobs, count = ndimage.label(opened, structure=_EIGHT_CONNECTED)
    if count == 0:
        return []
    agree = _agreeing_pixels(z, fg)
    out: list[BoolArray] = []
    for blob_index, blob_window in enumerate(ndimage.find_objects(blobs), start=1):
        if blob_window is None:
            continue
        blob = blobs == blob_index
        side_px = cube_edge_m * focal / float(np.median(z[blob]))
        area = int(np.count_nonzero(blob))
        if not (MIN_AREA_SHARE * side_px**2 <= area <= MAX_AREA_SHARE * side_px**2):
            continue
        if max(s.stop - s.start for s in blob_window) > np.sqrt(3.0) * side_px + BOX_MARGIN_PX:
            continue
        used = blob & agree
        if np.count_nonzero(used) < MIN_USED_PIXELS:
            continue
        # Mixed pixels that happen to agree with one another: off the cube's surface, which
        # lies within its half diagonal of the median depth.
        used &= np.abs(z - np.median(z[used])) <= DEPTH_BAND_SHARE * cube_edge_m
        if np.count_nonzero(used) < MIN_USED_PIXELS:
            continue
        out.append(used)
    return out


def _agreeing_pixels(z: FloatArray, fg: BoolArray) -> BoolArray:
    """Foreground pixels within :data:`NEIGHBOUR_AGREEMENT_M` of the median of their
    foreground 8-neighbours, with at least :data:`MIN_AGREEING_NEIGHBOURS` of them."""
    h, w = z.shape
    rows, cols = np.nonzero(fg)
    padded = np.pad(np.where(fg, z, np.inf), 1, constant_values=np.inf)
    around = np.sort(
        np.stack([padded[rows + 1 + dr, cols + 1 + dc] for dr, dc in _NEIGHBOUR_OFFSETS]),
        axis=0,
    )
    count = np.sum(np.isfinite(around), axis=0)
    enough = count >= MIN_AGREEING_NEIGHBOURS
    rows, cols, around, count = rows[enough], cols[enough], around[:, enough], count[enough]
    columns = np.arange(count.size)
    median = 0.5 * (around[(count - 1) // 2, columns] + around[count // 2, columns])
    out = np.zeros((h, w), dtype=bool)
    out[rows, cols] = np.abs(z[rows, cols] - median) <= NEIGHBOUR_AGREEMENT_M
    return out


def surface_normals(grid: FloatArray) -> FloatArray:
    """Unit normals ``(M, 3)`` from central differences of a point window ``(h, w, 3)`` (NaN
    where unused), at pixels whose four direct neighbours are used; turned to face the
    camera."""
    if grid.shape[0] < 3 or grid.shape[1] < 3:
        return np.zeros((0, 3))
    across = grid[1:-1, 2:] - grid[1:-1, :-2]
    down = grid[2:, 1:-1] - grid[:-2, 1:-1]
    normal = np.cross(across, down).reshape(-1, 3)
    centre = grid[1:-1, 1:-1].reshape(-1, 3)
    ok = np.isfinite(normal).all(axis=1) & np.isfinite(centre).all(axis=1)
    normal, centre = normal[ok], centre[ok]
    length = np.linalg.norm(normal, axis=1)
    normal, centre = normal[length > 0], centre[length > 0]
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    facing = np.sign(np.sum(normal * centre, axis=1))
    return np.asarray(normal * np.where(facing > 0, -1.0, 1.0)[:, None])


def fit_cube_axes(normals: FloatArray, ray: FloatArray) -> FloatArray:
    """Rotation (columns: the cube's edge directions) whose faces toward the camera best
    match the surface normals: each normal is assigned to the nearest face normal and the
    rotation re-solved (Wahba's problem by SVD), from :data:`FIT_AXIS_STARTS` starts at once;
    the best fit wins."""
    axes = _AXIS_STARTS.copy()  # (S, 3, 3)
    starts = np.arange(axes.shape[0])[:, None]
    for _ in range(FIT_AXIS_ITERATIONS):
        sign = np.where(ray @ axes > 0, -1.0, 1.0)  # (S, 3): turn each face toward the camera
        nearest = np.argmax(normals @ (axes * sign[:, None, :]), axis=2)  # (S, N)
        # Wahba: B = sum_n normal_n target_n^T with target_n = sign_k e_k of its face k.
        targets = np.zeros((axes.shape[0], normals.shape[0], 3))
        np.put_along_axis(targets, nearest[..., None], sign[starts, nearest][..., None], axis=2)
        u, _, vt = np.linalg.svd(normals.T @ targets)
        u[:, :, 2] *= np.sign(np.linalg.det(u @ vt))[:, None]
        axes = u @ vt
    sign = np.where(ray @ axes > 0, -1.0, 1.0)
    cost = np.sum(1.0 - np.max(normals @ (axes * sign[:, None, :]), axis=2), axis=1)
    return np.asarray(axes[int(np.argmin(cost))])


def fit_cube_centre(
    grid: FloatArray, initial: FloatArray, cube_edge_m: float = WAND_CUBE_EDGE_M
) -> FloatArray | None:
    """The cube's centre fitted to its visible faces, or ``None`` when the surface is too
    small to fit or the fit goes astray.

    ``grid``: the cube's used surface points as a pixel window ``(h, w, 3)`` (NaN where
    unused); ``initial``: a first estimate of the centre. The orientation starts from
    :func:`fit_cube_axes`; then, a few times over, each point is assigned to the face toward
    the camera it lies nearest, and the centre and a small rotation are solved together
    (Gauss-Newton) from ``n_k . (p - c) = a/2`` for every point, with loose priors on
    ``initial`` and on the starting orientation for what no seen face fixes (a cube seen
    face-on fixes its centre along the ray, not across the face).
    """
    normals = surface_normals(grid)
    if normals.shape[0] < MIN_FIT_NORMALS:
        return None
    points = grid[np.isfinite(grid[..., 0])]
    ray = initial / np.linalg.norm(initial)
    axes = fit_cube_axes(normals, ray)
    half = 0.5 * cube_edge_m
    centre = np.asarray(initial, dtype=np.float64)
    turned = np.zeros(3)  # rotation applied to the starting axes so far (rotation vector)
    prior = np.diag(  # inverse variances of the priors
        np.concatenate([np.full(3, FIT_ROTATION_PRIOR_RAD**-2), np.full(3, FIT_PRIOR_SIGMA_M**-2)])
    )
    for iteration in range(FIT_ITERATIONS):
        faces = (axes * np.where(ray @ axes > 0, -1.0, 1.0)[None, :]).T  # rows: toward camera
        offset = points - centre
        face = faces[np.argmax(offset @ faces.T, axis=1)]
        residual = np.sum(face * offset, axis=1) - half
        keep = np.abs(residual) <= FIT_OUTLIER_M if iteration else np.ones(residual.size, bool)
        if np.count_nonzero(keep) < MIN_USED_PIXELS:
            return None
        # d residual / d rotation = n x (p - c); d residual / d centre = -n. Normal
        # equations of the weighted points plus the priors (6 x 6).
        jacobian = np.hstack([np.cross(face[keep], offset[keep]), -face[keep]])
        state = np.concatenate([turned, centre - initial])
        normal = jacobian.T @ jacobian / FIT_POINT_SIGMA_M**2 + prior
        gradient = jacobian.T @ residual[keep] / FIT_POINT_SIGMA_M**2 + prior @ state
        step = -np.linalg.solve(normal, gradient)
        axes = _rotation_matrix(step[:3]) @ axes
        turned += step[:3]
        centre = centre + step[3:]
        if np.linalg.norm(step[3:]) < FIT_CONVERGED_M and iteration:
            break
    if np.linalg.norm(centre - initial) > FIT_MAX_SHIFT_SHARE * cube_edge_m:
        return None
    return centre


def _rotation_matrix(rotation_vector: FloatArray) -> FloatArray:
    """Rodrigues' formula."""
    angle = float(np.linalg.norm(rotation_vector))
    if angle < 1e-12:
        return np.eye(3)
    k = rotation_vector / angle
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.asarray(np.eye(3) + np.sin(angle) * cross + (1.0 - np.cos(angle)) * cross @ cross)
