/* A fake Kinect for Windows SDK 2.0 runtime (Kinect20.dll) for the tests: GetDefaultKinectSensor
 * and the COM interfaces the kinect2 driver calls, each an object whose first member points
 * at a table of methods in the order of Kinect.h's C-style vtables (IUnknown's three first),
 * with reference counts. It plays one standing body at 30 fps (two with FAKE_KINECT_BODIES=2)
 * and a depth image mirrored as the real sensor's is. Written for this project from the SDK's
 * documentation. FAKE_KINECT_AVAILABLE=0: no sensor ever becomes available. */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef int32_t HRESULT;
#define S_OK 0
#define E_PENDING ((HRESULT)0x8000000A)
#define E_NOTIMPL ((HRESULT)0x80004001)
#define E_INVALIDARG ((HRESULT)0x80070057)

typedef struct { float x, y, z; } CameraSpacePoint;
typedef struct { float x, y; } DepthSpacePoint;
typedef struct { int32_t JointType; CameraSpacePoint Position; int32_t TrackingState; } Joint;
typedef struct { float FocalLengthX, FocalLengthY, PrincipalPointX, PrincipalPointY, R2, R4, R6; } CameraIntrinsics;
_Static_assert(sizeof(Joint) == 20, "Joint");
_Static_assert(sizeof(CameraIntrinsics) == 28, "CameraIntrinsics");

#define WIDTH 512
#define HEIGHT 424
#define FX 365.5f
#define CX 257.25f
#define CY 206.75f

typedef struct object object;
struct object { void **vtbl; int refs; int kind; int frame; int slot; };
enum { SENSOR, BODY_SOURCE, BODY_READER, BODY_FRAME, BODY, DEPTH_SOURCE, DEPTH_READER, DEPTH_FRAME, MAPPER };

static int g_live;
static int g_open;
static struct timespec g_t0;
static int g_next_body, g_next_depth;
static char g_calls[8192];

static void called(const char *name) {
    if (strlen(g_calls) + strlen(name) + 2 < sizeof g_calls) { strcat(g_calls, name); strcat(g_calls, " "); }
}
static int env_int(const char *name, int fallback) { const char *v = getenv(name); return v ? atoi(v) : fallback; }
static double since_open(void) {
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    return (now.tv_sec - g_t0.tv_sec) + 1e-9 * (now.tv_nsec - g_t0.tv_nsec);
}

const char *fake_calls(void) { return g_calls; }
int fake_live_objects(void) { return g_live; }
void fake_reset(void) { g_calls[0] = 0; g_live = 0; g_open = 0; }

static object *make(void **vtbl, int kind) {
    object *o = calloc(1, sizeof *o);
    o->vtbl = vtbl; o->refs = 1; o->kind = kind;
    g_live++;
    return o;
}

static HRESULT query_interface(object *self, const void *iid, void **out) { (void)self; (void)iid; *out = NULL; return E_NOTIMPL; }
static uint32_t add_ref(object *self) { return (uint32_t)++self->refs; }
static uint32_t release(object *self) {
    int left = --self->refs;
    if (left == 0) { free(self); g_live--; }
    return (uint32_t)left;
}
static HRESULT not_implemented(void) { return E_NOTIMPL; }
#define UNKNOWN (void *)query_interface, (void *)add_ref, (void *)release
#define NI (void *)not_implemented

/* IBody: GetJoints (3) ... get_TrackingId (14), get_IsTracked (15). */
static HRESULT body_get_joints(object *self, uint32_t capacity, Joint *joints) {
    static const float standing[25][3] = {  /* Kinect camera space: x to the sensor's left, y up */
        {0, 0, 0}, {0, .25f, 0}, {0, .55f, 0}, {0, .7f, 0},
        {.18f, .45f, 0}, {.2f, .18f, 0}, {.21f, -.06f, 0}, {.215f, -.13f, 0},
        {-.18f, .45f, 0}, {-.2f, .18f, 0}, {-.21f, -.06f, 0}, {-.215f, -.13f, 0},
        {.095f, -.02f, 0}, {.1f, -.45f, 0}, {.1f, -.88f, 0}, {.1f, -.93f, -.12f},
        {-.095f, -.02f, 0}, {-.1f, -.45f, 0}, {-.1f, -.88f, 0}, {-.1f, -.93f, -.12f},
        {0, .48f, 0}, {.22f, -.2f, 0}, {.18f, -.12f, 0}, {-.22f, -.2f, 0}, {-.18f, -.12f, 0},
    };
    if (capacity < 25) return E_INVALIDARG;
    float dx = self->slot == 2 ? 0.001f * (float)self->frame : 1.0f, z = self->slot == 2 ? 2.0f : 1.5f;
    for (int j = 0; j < 25; j++) {
        joints[j].JointType = j;
        joints[j].Position.x = standing[j][0] + dx;
        joints[j].Position.y = standing[j][1];
        joints[j].Position.z = standing[j][2] + z;
        joints[j].TrackingState = 2;
    }
    joints[7].TrackingState = 1;  /* the left hand inferred */
    joints[19].TrackingState = 0;  /* the right foot not tracked, at the origin as the SDK leaves it */
    joints[19].Position.x = joints[19].Position.y = joints[19].Position.z = 0.0f;
    return S_OK;
}
static HRESULT body_get_tracking_id(object *self, uint64_t *id) { *id = 72057594037927936ull + (uint64_t)self->slot; return S_OK; }
static HRESULT body_get_is_tracked(object *self, uint8_t *tracked) {
    int bodies = env_int("FAKE_KINECT_BODIES", 1);
    *tracked = self->slot == 2 || (bodies == 2 && self->slot == 4);
    return S_OK;
}
static void *body_vtbl[] = { UNKNOWN, (void *)body_get_joints, NI, NI, NI, NI, NI, NI, NI, NI, NI, NI,
                             (void *)body_get_tracking_id, (void *)body_get_is_tracked };

/* IBodyFrame: GetAndRefreshBodyData (3), get_FloorClipPlane (4), get_RelativeTime (5). */
static HRESULT body_frame_refresh(object *self, uint32_t capacity, object **bodies) {
    if (capacity != 6) return E_INVALIDARG;  /* BODY_COUNT */
    for (int k = 0; k < 6; k++) {
        if (bodies[k] == NULL) { bodies[k] = make(body_vtbl, BODY); bodies[k]->slot = k; }
        bodies[k]->frame = self->frame;  /* refreshed in place, as the SDK does */
    }
    return S_OK;
}
static HRESULT relative_time(object *self, int64_t *ticks) { *ticks = 10000000ll + 333333ll * self->frame; return S_OK; }
static void *body_frame_vtbl[] = { UNKNOWN, (void *)body_frame_refresh, NI, (void *)relative_time };

/* IBodyFrameReader / IDepthFrameReader: three event methods, AcquireLatestFrame (6). */
static HRESULT body_reader_acquire(object *self, object **frame) {
    (void)self;
    if (g_next_body > since_open() * 30.0) return E_PENDING;
    *frame = make(body_frame_vtbl, BODY_FRAME);
    (*frame)->frame = g_next_body++;
    return S_OK;
}
static void *body_reader_vtbl[] = { UNKNOWN, NI, NI, NI, (void *)body_reader_acquire };

/* IDepthFrame: CopyFrameDataToArray (3), AccessUnderlyingBuffer (4), get_FrameDescription (5),
 * get_RelativeTime (6). The image is mirrored: its columns grow to the sensor's left. */
static HRESULT depth_copy(object *self, uint32_t capacity, uint16_t *data) {
    if (capacity != WIDTH * HEIGHT) return E_INVALIDARG;
    for (int v = 0; v < HEIGHT; v++)
        for (int u = 0; u < WIDTH; u++)  /* a wall at 3 m; 2 m where x is 0.2-0.4 m to the left */
            data[v * WIDTH + u] = (u > CX + FX * 0.1f && u < CX + FX * 0.2f) ? 2000 : 3000;
    data[0] = (uint16_t)self->frame;
    return S_OK;
}
static void *depth_frame_vtbl[] = { UNKNOWN, (void *)depth_copy, NI, NI, (void *)relative_time };
static HRESULT depth_reader_acquire(object *self, object **frame) {
    (void)self;
    if (g_next_depth > since_open() * 30.0) return E_PENDING;
    *frame = make(depth_frame_vtbl, DEPTH_FRAME);
    (*frame)->frame = g_next_depth++;
    return S_OK;
}
static void *depth_reader_vtbl[] = { UNKNOWN, NI, NI, NI, (void *)depth_reader_acquire };

/* IBodyFrameSource: events, get_IsActive (6), get_BodyCount (7), OpenReader (8);
 * IDepthFrameSource: events, get_IsActive (6), OpenReader (7). */
static HRESULT body_source_open_reader(object *self, object **reader) { (void)self; called("body_open_reader"); *reader = make(body_reader_vtbl, BODY_READER); return S_OK; }
static void *body_source_vtbl[] = { UNKNOWN, NI, NI, NI, NI, NI, (void *)body_source_open_reader };
static HRESULT depth_source_open_reader(object *self, object **reader) { (void)self; called("depth_open_reader"); *reader = make(depth_reader_vtbl, DEPTH_READER); return S_OK; }
static void *depth_source_vtbl[] = { UNKNOWN, NI, NI, NI, NI, (void *)depth_source_open_reader };

/* ICoordinateMapper: MapCameraPointsToDepthSpace (10), GetDepthCameraIntrinsics (19). */
static HRESULT map_points_to_depth(object *self, uint32_t n, const CameraSpacePoint *in, uint32_t m, DepthSpacePoint *out) {
    (void)self;
    if (n != m) return E_INVALIDARG;
    for (uint32_t k = 0; k < n; k++) {  /* mirrored: x to the left lands right of the centre */
        out[k].x = CX + FX * in[k].x / in[k].z;
        out[k].y = CY - FX * in[k].y / in[k].z;
    }
    return S_OK;
}
static HRESULT depth_intrinsics(object *self, CameraIntrinsics *k) {
    (void)self;
    memset(k, 0, sizeof *k);
    if (since_open() < 0.1) return S_OK;  /* zeros until the sensor has streamed */
    k->FocalLengthX = k->FocalLengthY = FX; k->PrincipalPointX = CX; k->PrincipalPointY = CY;
    return S_OK;
}
static void *mapper_vtbl[] = { UNKNOWN, NI, NI, NI, NI, NI, NI, NI, (void *)map_points_to_depth,
                               NI, NI, NI, NI, NI, NI, NI, NI, (void *)depth_intrinsics };

/* IKinectSensor: events, Open (6), Close (7), get_IsOpen (8), get_IsAvailable (9),
 * get_ColorFrameSource (10), get_DepthFrameSource (11), get_BodyFrameSource (12), ...,
 * get_CoordinateMapper (18). */
static HRESULT sensor_open(object *self) { (void)self; called("open"); g_open = 1; clock_gettime(CLOCK_MONOTONIC, &g_t0); g_next_body = g_next_depth = 0; return S_OK; }
static HRESULT sensor_close(object *self) { (void)self; called("close"); g_open = 0; return S_OK; }
static HRESULT sensor_is_available(object *self, uint8_t *available) {
    (void)self;
    *available = g_open && env_int("FAKE_KINECT_AVAILABLE", 1) && since_open() > 0.05;
    return S_OK;
}
static HRESULT sensor_depth_source(object *self, object **out) { (void)self; *out = make(depth_source_vtbl, DEPTH_SOURCE); return S_OK; }
static HRESULT sensor_body_source(object *self, object **out) { (void)self; *out = make(body_source_vtbl, BODY_SOURCE); return S_OK; }
static HRESULT sensor_mapper(object *self, object **out) { (void)self; *out = make(mapper_vtbl, MAPPER); return S_OK; }
static void *sensor_vtbl[] = { UNKNOWN, NI, NI, NI, (void *)sensor_open, (void *)sensor_close, NI,
                               (void *)sensor_is_available, NI, (void *)sensor_depth_source,
                               (void *)sensor_body_source, NI, NI, NI, NI, NI, (void *)sensor_mapper };

_Static_assert(sizeof body_vtbl / sizeof(void *) == 16, "IBody slots 0-15");
_Static_assert(sizeof body_frame_vtbl / sizeof(void *) == 6, "IBodyFrame slots 0-5");
_Static_assert(sizeof body_reader_vtbl / sizeof(void *) == 7, "reader slots 0-6");
_Static_assert(sizeof depth_frame_vtbl / sizeof(void *) == 7, "IDepthFrame slots 0-6");
_Static_assert(sizeof body_source_vtbl / sizeof(void *) == 9, "IBodyFrameSource slots 0-8");
_Static_assert(sizeof depth_source_vtbl / sizeof(void *) == 8, "IDepthFrameSource slots 0-7");
_Static_assert(sizeof mapper_vtbl / sizeof(void *) == 20, "ICoordinateMapper slots 0-19");
_Static_assert(sizeof sensor_vtbl / sizeof(void *) == 19, "IKinectSensor slots 0-18");

HRESULT GetDefaultKinectSensor(object **sensor) {
    called("get_default_sensor");
    *sensor = make(sensor_vtbl, SENSOR);
    return S_OK;
}
