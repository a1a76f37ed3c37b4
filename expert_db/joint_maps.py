"""Where each Kinect v2 joint comes from in the skeletons of other naming schemes.

A table gives, for every Kinect joint, one or more candidate sources in the file's
skeleton; the first candidate whose joints all exist wins. A source is a fixed blend of
file points (a joint, or an End Site named ``'<parent>/End'``) or a point part-way along a
chain of bones. Joints a table leaves out are synthesized afterwards from other Kinect
joints by :func:`fill_missing_joints`, or left NaN with tracking state 0.

Placement choices shared by all tables (Kinect v2's own joint placement as reference):
- SpineBase is the pelvis (the root), the hips are the hip joint centres (thigh roots).
- SpineShoulder is the base of the neck (just above the shoulder joints), Neck is the top
  of the neck (base of the skull), Head is inside the head, above the Neck.
- Hand is the knuckles of the middle finger, HandTip the fingertip, Foot the ball of the
  foot (or the toe end site where the skeleton has no toe joint).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from capture.placement import HAND_TIP_EXTENSION, NECK_FRACTION, SPINE_MID_FRACTION
from capture.skeleton import INFERRED, JOINT_COUNT, NOT_TRACKED, TRACKED, Joint

END_SITE_SUFFIX = "/End"


@dataclass(frozen=True)
class Blend:
    """A fixed weighted mean of file points (weights sum to 1)."""

    weights: tuple[tuple[str, float], ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.weights)


@dataclass(frozen=True)
class AlongChain:
    """The point at ``fraction`` of the rest-pose length of the bone chain start -> end.

    ``start`` must be an ancestor of ``end``.
    """

    start: str
    end: str
    fraction: float


Source = Blend | AlongChain


def at(name: str) -> Blend:
    """The file point ``name`` itself."""
    return Blend(((name, 1.0),))


def between(a: str, b: str, t: float = 0.5) -> Blend:
    """The point ``a + t (b - a)``."""
    return Blend(((a, 1.0 - t), (b, t)))


def end_of(name: str) -> str:
    """Name of the End Site below joint ``name``."""
    return name + END_SITE_SUFFIX


@dataclass(frozen=True)
class Naming:
    """A naming scheme: the joints that identify it and the source of each Kinect joint."""

    name: str
    description: str
    signature: frozenset[str]
    sources: Mapping[Joint, tuple[Source, ...]]


def normalise_name(name: str) -> str:
    """Lower case, without a namespace prefix (``mixamorig:Hips`` -> ``hips``)."""
    return name.rsplit(":", 1)[-1].lower()


def _sided(
    left: Mapping[str, tuple[Source, ...]], right: Mapping[str, tuple[Source, ...]]
) -> dict[Joint, tuple[Source, ...]]:
    out: dict[Joint, tuple[Source, ...]] = {}
    for part, srcs in left.items():
        out[Joint[part + "Left"]] = srcs
    for part, srcs in right.items():
        out[Joint[part + "Right"]] = srcs
    return out


# cgspeed's Daz/Poser-friendly CMU release (the cmu_salsa files): hip abdomen chest neck
# head, r/l Collar Shldr ForeArm Hand with two-segment fingers, Buttock Thigh Shin Foot.
DAZ = Naming(
    name="daz",
    description="Daz/Poser (hip, abdomen, chest, rShldr, rThigh, ...)",
    signature=frozenset(
        {
            "hip",
            "abdomen",
            "chest",
            "neck",
            "head",
            "rshldr",
            "lshldr",
            "rforearm",
            "lforearm",
            "rhand",
            "lhand",
            "rthigh",
            "lthigh",
            "rshin",
            "lshin",
            "rfoot",
            "lfoot",
        }
    ),
    sources={
        Joint.SpineBase: (at("hip"),),
        Joint.SpineMid: (AlongChain("hip", "neck", SPINE_MID_FRACTION),),
        Joint.SpineShoulder: (at("neck"),),
        Joint.Neck: (at("head"),),
        # The head joint is the base of the skull; the eyes are at the head's mid height.
        Joint.Head: (
            Blend((("head", 0.5), ("leftEye", 0.25), ("rightEye", 0.25))),
            at("head"),
        ),
        **_sided(
            {
                "Shoulder": (at("lShldr"),),
                "Elbow": (at("lForeArm"),),
                "Wrist": (at("lHand"),),
                "Hand": (at("lMid1"),),
                "HandTip": (at(end_of("lMid2")),),
                "Thumb": (at(end_of("lThumb2")),),
                "Hip": (at("lThigh"),),
                "Knee": (at("lShin"),),
                "Ankle": (at("lFoot"),),
                "Foot": (at(end_of("lFoot")),),
            },
            {
                "Shoulder": (at("rShldr"),),
                "Elbow": (at("rForeArm"),),
                "Wrist": (at("rHand"),),
                "Hand": (at("rMid1"),),
                "HandTip": (at(end_of("rMid2")),),
                "Thumb": (at(end_of("rThumb2")),),
                "Hip": (at("rThigh"),),
                "Knee": (at("rShin"),),
                "Ankle": (at("rFoot"),),
                "Foot": (at(end_of("rFoot")),),
            },
        ),
    },
)

# cgspeed's 3ds Max-friendly CMU release (the cmu_131 files): Hips LHipJoint LeftHip
# LeftKnee LeftAnkle LeftToe, lowerback Chest Chest2 lowerneck Neck Head, LeftCollar
# LeftShoulder LeftElbow LeftWrist lhand LFingers LThumb. Each joint sits at the start of
# the CMU bone it is named after, so LeftHip is the hip joint centre.
CMU_3DSMAX = Naming(
    name="cmu_3dsmax",
    description="CMU 3ds Max (Hips, LHipJoint, LeftHip, LeftKnee, ...)",
    signature=frozenset(
        {
            "hips",
            "lhipjoint",
            "rhipjoint",
            "lefthip",
            "righthip",
            "leftknee",
            "rightknee",
            "leftankle",
            "rightankle",
            "leftshoulder",
            "rightshoulder",
            "leftelbow",
            "rightelbow",
            "leftwrist",
            "rightwrist",
            "neck",
            "head",
        }
    ),
    sources={
        Joint.SpineBase: (at("Hips"),),
        Joint.SpineMid: (AlongChain("Hips", "Neck", SPINE_MID_FRACTION),),
        Joint.SpineShoulder: (at("Neck"),),
        Joint.Neck: (at("Head"),),
        Joint.Head: (between("Head", end_of("Head")), at("Head")),
        **_sided(
            {
                "Shoulder": (at("LeftShoulder"),),
                "Elbow": (at("LeftElbow"),),
                "Wrist": (at("LeftWrist"),),
                "Hand": (at("LFingers"),),
                "HandTip": (at(end_of("LFingers")),),
                "Thumb": (at(end_of("LThumb")),),
                "Hip": (at("LeftHip"),),
                "Knee": (at("LeftKnee"),),
                "Ankle": (at("LeftAnkle"),),
                "Foot": (at("LeftToe"), at(end_of("LeftAnkle"))),
            },
            {
                "Shoulder": (at("RightShoulder"),),
                "Elbow": (at("RightElbow"),),
                "Wrist": (at("RightWrist"),),
                "Hand": (at("RFingers"),),
                "HandTip": (at(end_of("RFingers")),),
                "Thumb": (at(end_of("RThumb")),),
                "Hip": (at("RightHip"),),
                "Knee": (at("RightKnee"),),
                "Ankle": (at("RightAnkle"),),
                "Foot": (at("RightToe"), at(end_of("RightAnkle"))),
            },
        ),
    },
)


def _mb_side(side: str) -> dict[str, tuple[Source, ...]]:
    s = side
    return {
        "Shoulder": (at(f"{s}Arm"),),
        "Elbow": (at(f"{s}ForeArm"),),
        "Wrist": (at(f"{s}Hand"),),
        "Hand": (at(f"{s}HandMiddle1"), at(f"{s}FingerBase"), at(f"{s}HandIndex1")),
        "HandTip": (
            at(f"{s}HandMiddle4"),
            at(end_of(f"{s}HandMiddle3")),
            at(end_of(f"{s}HandIndex1")),
            at(end_of(f"{s}FingerBase")),
        ),
        "Thumb": (
            at(f"{s}HandThumb4"),
            at(end_of(f"{s}HandThumb3")),
            at(end_of(f"{s[0]}Thumb")),
        ),
        "Hip": (at(f"{s}UpLeg"),),
        "Knee": (at(f"{s}Leg"),),
        "Ankle": (at(f"{s}Foot"),),
        "Foot": (at(f"{s}ToeBase"), at(end_of(f"{s}Foot"))),
    }


# MotionBuilder / HumanIK naming (Mixamo, cgspeed's MotionBuilder-friendly CMU release):
# Hips Spine Spine1 Neck Head, LeftShoulder (the clavicle) LeftArm LeftForeArm LeftHand,
# LeftUpLeg LeftLeg LeftFoot LeftToeBase. Namespace prefixes such as "mixamorig:" are ignored.
MOTIONBUILDER = Naming(
    name="motionbuilder",
    description="MotionBuilder/Mixamo (Hips, LeftUpLeg, LeftLeg, LeftArm, ...)",
    signature=frozenset(
        {
            "hips",
            "leftupleg",
            "rightupleg",
            "leftleg",
            "rightleg",
            "leftfoot",
            "rightfoot",
            "leftarm",
            "rightarm",
            "leftforearm",
            "rightforearm",
            "lefthand",
            "righthand",
            "neck",
            "head",
        }
    ),
    sources={
        Joint.SpineBase: (at("Hips"),),
        Joint.SpineMid: (AlongChain("Hips", "Neck", SPINE_MID_FRACTION),),
        Joint.SpineShoulder: (at("Neck"),),
        Joint.Neck: (at("Head"),),
        Joint.Head: (
            between("Head", "HeadTop_End"),
            between("Head", end_of("Head")),
            at("Head"),
        ),
        **_sided(_mb_side("Left"), _mb_side("Right")),
    },
)

NAMINGS: tuple[Naming, ...] = (DAZ, CMU_3DSMAX, MOTIONBUILDER)

# Without these a clip is of no use for scoring; the others may be synthesized or missing.
REQUIRED_JOINTS: tuple[Joint, ...] = (
    Joint.SpineBase,
    Joint.Head,
    Joint.ShoulderLeft,
    Joint.ElbowLeft,
    Joint.WristLeft,
    Joint.ShoulderRight,
    Joint.ElbowRight,
    Joint.WristRight,
    Joint.HipLeft,
    Joint.KneeLeft,
    Joint.AnkleLeft,
    Joint.HipRight,
    Joint.KneeRight,
    Joint.AnkleRight,
)


def detect_naming(joint_names: Iterable[str]) -> Naming | None:
    """The first naming whose signature joints all occur among ``joint_names``."""
    present = {normalise_name(n) for n in joint_names}
    for naming in NAMINGS:
        if naming.signature <= present:
            return naming
    return None


def kinect_joint_named(name: str) -> Joint | None:
    """The Kinect v2 joint called ``name`` (case-insensitive), or None."""
    wanted = name.strip().lower()
    for j in Joint:
        if j.name.lower() == wanted:
            return j
    return None


def fill_missing_joints(
    positions: npt.NDArray[np.float64], present: npt.NDArray[np.bool_]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.uint8]]:
    """Synthesize Kinect joints a skeleton lacks from the joints it has, in ``positions``
    itself (a long take's largest array is not copied; the readers own what they pass).

    ``positions``: ``(T, 25, 3)``; ``present``: ``(25,)``, which joints came from the file.
    Returns the completed positions and per-joint states: TRACKED for file joints,
    INFERRED for synthesized ones, NOT_TRACKED (NaN) where nothing fits:

    - SpineShoulder: midpoint of the shoulders;
    - SpineMid: :data:`SPINE_MID_FRACTION` of SpineBase -> SpineShoulder;
    - Neck: :data:`NECK_FRACTION` of SpineShoulder -> Head;
    - HandTip: :data:`HAND_TIP_EXTENSION` wrist->hand lengths beyond the hand;
    - Thumb and Foot are not synthesized: their direction is not given by other joints.
    """
    pos = positions
    have = present.copy()
    states = np.where(have, TRACKED, NOT_TRACKED).astype(np.uint8)
    if pos.shape[1] != JOINT_COUNT:
        raise ValueError(f"positions must have {JOINT_COUNT} joints, got {pos.shape[1]}")

    def put(j: Joint, value: npt.NDArray[np.float64]) -> None:
        pos[:, j] = value
        have[j] = True
        states[j] = INFERRED

    def lerp(a: Joint, b: Joint, t: float) -> npt.NDArray[np.float64]:
        return np.asarray(pos[:, a] + t * (pos[:, b] - pos[:, a]), dtype=np.float64)

    if not have[Joint.SpineShoulder] and have[Joint.ShoulderLeft] and have[Joint.ShoulderRight]:
        put(Joint.SpineShoulder, lerp(Joint.ShoulderLeft, Joint.ShoulderRight, 0.5))
    if not have[Joint.SpineMid] and have[Joint.SpineBase] and have[Joint.SpineShoulder]:
        put(Joint.SpineMid, lerp(Joint.SpineBase, Joint.SpineShoulder, SPINE_MID_FRACTION))
    if not have[Joint.Neck] and have[Joint.SpineShoulder] and have[Joint.Head]:
        put(Joint.Neck, lerp(Joint.SpineShoulder, Joint.Head, NECK_FRACTION))
    for wrist, hand, tip in (
        (Joint.WristLeft, Joint.HandLeft, Joint.HandTipLeft),
        (Joint.WristRight, Joint.HandRight, Joint.HandTipRight),
    ):
        if not have[tip] and have[wrist] and have[hand]:
            put(tip, lerp(wrist, hand, 1.0 + HAND_TIP_EXTENSION))
    pos[:, ~have] = np.nan
    return pos, states
