/* A fake Azure Kinect Sensor SDK (k4a 1.4) and Body Tracking SDK (k4abt 1.1) for the tests:
 * the documented functions the azure driver calls, with the documented struct layouts
 * (k4atypes.h, k4abttypes.h), playing a depth camera at 30 fps and one standing body (two
 * when FAKE_K4ABT_BODIES=2). Written for this project from the SDKs' documentation.
 *
 * Controlled by environment variables read when a device opens:
 *   FAKE_K4A_DEVICES (1)      devices attached
 *   FAKE_K4A_SYNC_IN / _OUT (0) cables in the sync jacks
 *   FAKE_K4ABT_FAIL (0)       1: the tracker will not start
 *   FAKE_K4ABT_QUEUE (3)      captures the tracker holds before enqueue times out
 * and inspected by the tests through fake_* functions (the calls made, in order; handles
 * still alive; the configurations received). */
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef struct { int color_format, color_resolution, depth_mode, camera_fps; bool synchronized_images_only;
                 int32_t depth_delay_off_color_usec; int wired_sync_mode; uint32_t subordinate_delay_off_master_usec;
                 bool disable_streaming_indicator; } k4a_device_configuration_t;
typedef struct { float rotation[9]; float translation[3]; } k4a_calibration_extrinsics_t;
typedef struct { int type; unsigned int parameter_count; float parameters[15]; } k4a_calibration_intrinsics_t;
typedef struct { k4a_calibration_extrinsics_t extrinsics; k4a_calibration_intrinsics_t intrinsics;
                 int resolution_width, resolution_height; float metric_radius; } k4a_calibration_camera_t;
typedef struct { k4a_calibration_camera_t depth_camera_calibration, color_camera_calibration;
                 k4a_calibration_extrinsics_t extrinsics[4][4]; int depth_mode, color_resolution; } k4a_calibration_t;
typedef struct { float position[3]; float orientation[4]; int confidence_level; } k4abt_joint_t;
typedef struct { k4abt_joint_t joints[32]; } k4abt_skeleton_t;
typedef struct { int sensor_orientation, processing_mode; int32_t gpu_device_id; const char *model_path; }
    k4abt_tracker_configuration_t;

_Static_assert(sizeof(k4a_device_configuration_t) == 36, "k4a_device_configuration_t");
_Static_assert(sizeof(k4a_calibration_camera_t) == 128, "k4a_calibration_camera_t");
_Static_assert(sizeof(k4a_calibration_t) == 1032, "k4a_calibration_t");
_Static_assert(sizeof(k4abt_joint_t) == 32, "k4abt_joint_t");

enum { OK = 0, FAILED = 1, TIMEOUT = 2, TOO_SMALL = 2 };
#define WIDTH 640
#define HEIGHT 576
#define FX 504.25f
#define FY 504.5f
#define CX 321.75f
#define CY 330.25f

typedef struct { int refs; uint64_t usec; int frame; } capture_t;
typedef struct { int refs; uint64_t usec; uint16_t *pixels; } image_t;
typedef struct { uint64_t usec; int frame; int bodies; } body_frame_t;
typedef struct { int open, started; int sync_in, sync_out; struct timespec t0; int next_frame; } device_t;
typedef struct { capture_t *queue[8]; int size, room; } tracker_t;

static device_t g_device;
static char g_calls[8192];
static int g_live;  /* captures, images and body frames not yet released */
static k4a_device_configuration_t g_config;
static k4abt_tracker_configuration_t g_tracker_config;
static float g_tracker_fx;

static void called(const char *name) {
    if (strlen(g_calls) + strlen(name) + 2 < sizeof g_calls) { strcat(g_calls, name); strcat(g_calls, " "); }
}
static int env_int(const char *name, int fallback) { const char *v = getenv(name); return v ? atoi(v) : fallback; }

const char *fake_calls(void) { return g_calls; }
int fake_live_handles(void) { return g_live; }
void fake_last_config(int out[6]) {
    out[0] = g_config.depth_mode; out[1] = g_config.camera_fps; out[2] = g_config.color_resolution;
    out[3] = g_config.wired_sync_mode; out[4] = (int)g_config.subordinate_delay_off_master_usec;
    out[5] = g_config.synchronized_images_only;
}
void fake_tracker_config(int out[4]) {
    out[0] = g_tracker_config.sensor_orientation; out[1] = g_tracker_config.processing_mode;
    out[2] = g_tracker_config.gpu_device_id; out[3] = g_tracker_config.model_path == NULL;
}
float fake_tracker_fx(void) { return g_tracker_fx; }
void fake_reset(void) { memset(&g_device, 0, sizeof g_device); g_calls[0] = 0; g_live = 0; }

uint32_t k4a_device_get_installed_count(void) { called("get_installed_count"); return (uint32_t)env_int("FAKE_K4A_DEVICES", 1); }

int k4a_device_open(uint32_t index, void **handle) {
    called("open");
    if (index >= (uint32_t)env_int("FAKE_K4A_DEVICES", 1) || g_device.open) return FAILED;
    memset(&g_device, 0, sizeof g_device);
    g_device.open = 1;
    g_device.sync_in = env_int("FAKE_K4A_SYNC_IN", 0);
    g_device.sync_out = env_int("FAKE_K4A_SYNC_OUT", 0);
    *handle = &g_device;
    return OK;
}

void k4a_device_close(void *device) { called("close"); ((device_t *)device)->open = 0; }

int k4a_device_get_serialnum(void *device, char *serial, size_t *size) {
    static const char number[] = "000123456789";
    called("get_serialnum");
    if (device != &g_device) return FAILED;
    if (serial == NULL || *size < sizeof number) { *size = sizeof number; return TOO_SMALL; }
    memcpy(serial, number, sizeof number);
    *size = sizeof number;
    return OK;
}

int k4a_device_get_sync_jack(void *device, bool *in, bool *out) {
    called("get_sync_jack");
    *in = ((device_t *)device)->sync_in; *out = ((device_t *)device)->sync_out;
    return OK;
}

int k4a_device_get_calibration(void *device, int depth_mode, int color_resolution, k4a_calibration_t *c) {
    called("get_calibration");
    if (device != &g_device || depth_mode != 2 || color_resolution != 0) return FAILED;
    memset(c, 0, sizeof *c);
    k4a_calibration_intrinsics_t *k = &c->depth_camera_calibration.intrinsics;
    k->type = 4; /* Brown-Conrady */
    k->parameter_count = 14;
    k->parameters[0] = CX; k->parameters[1] = CY; k->parameters[2] = FX; k->parameters[3] = FY;
    c->depth_camera_calibration.resolution_width = WIDTH;
    c->depth_camera_calibration.resolution_height = HEIGHT;
    c->depth_camera_calibration.metric_radius = 1.74f;
    c->depth_camera_calibration.extrinsics.rotation[0] = 1.0f;
    c->depth_mode = depth_mode;
    c->color_resolution = color_resolution;
    return OK;
}

int k4a_device_start_cameras(void *device, const k4a_device_configuration_t *config) {
    called("start_cameras");
    device_t *d = device;
    g_config = *config;
    if (config->depth_mode != 2 || config->camera_fps != 2) return FAILED;
    if (config->wired_sync_mode == 2 && !d->sync_in) return FAILED;  /* no master pulse */
    if (config->wired_sync_mode == 1 && !d->sync_out) return FAILED;
    clock_gettime(CLOCK_MONOTONIC, &d->t0);
    d->started = 1;
    d->next_frame = 0;
    return OK;
}

void k4a_device_stop_cameras(void *device) { called("stop_cameras"); ((device_t *)device)->started = 0; }

int k4a_device_get_capture(void *device, void **capture, int32_t timeout_ms) {
    device_t *d = device;
    struct timespec now;
    (void)timeout_ms;
    if (!d->started) return FAILED;
    clock_gettime(CLOCK_MONOTONIC, &now);
    double elapsed = (now.tv_sec - d->t0.tv_sec) + 1e-9 * (now.tv_nsec - d->t0.tv_nsec);
    if (d->next_frame > elapsed * 30.0) return TIMEOUT;
    capture_t *c = calloc(1, sizeof *c);
    c->refs = 1;
    c->frame = d->next_frame++;
    c->usec = 1000000ull + (uint64_t)c->frame * 33333ull;  /* the device clock starts at 1 s */
    *capture = c;
    g_live++;
    return OK;
}

void k4a_capture_release(void *capture) {
    capture_t *c = capture;
    if (--c->refs == 0) { free(c); g_live--; }
}

void *k4a_capture_get_depth_image(void *capture) {
    capture_t *c = capture;
    image_t *image = calloc(1, sizeof *image);
    image->refs = 1;
    image->usec = c->usec;
    image->pixels = malloc(sizeof(uint16_t) * WIDTH * HEIGHT);
    for (int v = 0; v < HEIGHT; v++)
        for (int u = 0; u < WIDTH; u++)  /* a wall at 3 m; a 2 m box where the body stands */
            image->pixels[v * WIDTH + u] = (abs(u - WIDTH / 2) < 40 && abs(v - HEIGHT / 2) < 150) ? 2000 : 3000;
    image->pixels[0] = (uint16_t)c->frame;  /* which capture this is, in its first pixel */
    g_live++;
    return image;
}

uint8_t *k4a_image_get_buffer(void *image) { return (uint8_t *)((image_t *)image)->pixels; }
size_t k4a_image_get_size(void *image) { (void)image; return sizeof(uint16_t) * WIDTH * HEIGHT; }
int k4a_image_get_format(void *image) { (void)image; return 4; /* DEPTH16 */ }
int k4a_image_get_width_pixels(void *image) { (void)image; return WIDTH; }
int k4a_image_get_height_pixels(void *image) { (void)image; return HEIGHT; }
int k4a_image_get_stride_bytes(void *image) { (void)image; return 2 * WIDTH; }
uint64_t k4a_image_get_device_timestamp_usec(void *image) { return ((image_t *)image)->usec; }
void k4a_image_release(void *image) {
    image_t *i = image;
    if (--i->refs == 0) { free(i->pixels); free(i); g_live--; }
}

int k4abt_tracker_create(const k4a_calibration_t *calibration, k4abt_tracker_configuration_t config, void **tracker) {
    called("tracker_create");
    g_tracker_config = config;
    g_tracker_fx = calibration->depth_camera_calibration.intrinsics.parameters[2];
    if (env_int("FAKE_K4ABT_FAIL", 0)) return FAILED;
    tracker_t *t = calloc(1, sizeof *t);
    t->room = env_int("FAKE_K4ABT_QUEUE", 3);
    *tracker = t;
    return OK;
}

void k4abt_tracker_shutdown(void *tracker) { (void)tracker; called("tracker_shutdown"); }

void k4abt_tracker_destroy(void *tracker) {
    tracker_t *t = tracker;
    called("tracker_destroy");
    for (int k = 0; k < t->size; k++) k4a_capture_release(t->queue[k]);
    free(t);
}

int k4abt_tracker_enqueue_capture(void *tracker, void *capture, int32_t timeout_ms) {
    tracker_t *t = tracker;
    (void)timeout_ms;
    if (t->size >= t->room) return TIMEOUT;
    ((capture_t *)capture)->refs++;  /* the tracker holds its own reference */
    t->queue[t->size++] = capture;
    return OK;
}

int k4abt_tracker_pop_result(void *tracker, void **frame, int32_t timeout_ms) {
    tracker_t *t = tracker;
    (void)timeout_ms;
    if (t->size == 0) return TIMEOUT;
    capture_t *c = t->queue[0];
    memmove(t->queue, t->queue + 1, sizeof(capture_t *) * (size_t)(--t->size));
    body_frame_t *f = calloc(1, sizeof *f);
    f->usec = c->usec;
    f->frame = c->frame;
    f->bodies = env_int("FAKE_K4ABT_BODIES", 1);
    k4a_capture_release(c);
    *frame = f;
    g_live++;
    return OK;
}

uint32_t k4abt_frame_get_num_bodies(void *frame) { return (uint32_t)((body_frame_t *)frame)->bodies; }
uint32_t k4abt_frame_get_body_id(void *frame, uint32_t index) { (void)frame; return index == 0 ? 7u : 8u; }
uint64_t k4abt_frame_get_device_timestamp_usec(void *frame) { return ((body_frame_t *)frame)->usec; }
void k4abt_frame_release(void *frame) { free(frame); g_live--; }

/* A person standing 2 m ahead of the camera (mm; x right, y down), body 0 on the axis, body 1
 * a metre to the right and nearer; the whole body moves 1 mm right per frame. */
int k4abt_frame_get_body_skeleton(void *frame, uint32_t index, k4abt_skeleton_t *skeleton) {
    static const float standing[32][3] = {
        {0, 0, 0}, {0, -200, 0}, {0, -350, 0}, {0, -500, 0},               /* pelvis, navel, chest, neck */
        {-40, -470, 0}, {-180, -450, 0}, {-200, -180, 0}, {-210, 60, 0},  /* left clavicle..wrist */
        {-215, 130, 0}, {-220, 200, 0}, {-180, 120, 0},                   /* left hand, tip, thumb */
        {40, -470, 0}, {180, -450, 0}, {200, -180, 0}, {210, 60, 0},      /* right clavicle..wrist */
        {215, 130, 0}, {220, 200, 0}, {180, 120, 0},                      /* right hand, tip, thumb */
        {-95, 20, 0}, {-100, 450, 0}, {-100, 880, 0}, {-100, 930, -120},  /* left hip..foot */
        {95, 20, 0}, {100, 450, 0}, {100, 880, 0}, {100, 930, -120},      /* right hip..foot */
        {0, -700, 0}, {0, -680, -90}, {-30, -710, -80}, {-70, -700, 0},   /* head, nose, left eye, ear */
        {30, -710, -80}, {70, -700, 0},                                   /* right eye, ear */
    };
    body_frame_t *f = frame;
    if (index >= (uint32_t)f->bodies) return FAILED;
    float dx = index == 0 ? (float)f->frame : 1000.0f, dz = index == 0 ? 2000.0f : 1500.0f;
    for (int j = 0; j < 32; j++) {
        k4abt_joint_t *joint = &skeleton->joints[j];
        joint->position[0] = standing[j][0] + dx;
        joint->position[1] = standing[j][1];
        joint->position[2] = standing[j][2] + dz;
        joint->orientation[0] = 1.0f; joint->orientation[1] = joint->orientation[2] = joint->orientation[3] = 0.0f;
        joint->confidence_level = 2;  /* MEDIUM: what the SDK gives a seen joint */
    }
    skeleton->joints[8].confidence_level = 1;   /* the left hand predicted (LOW) */
    skeleton->joints[25].confidence_level = 0;  /* the right foot out of range (NONE) */
    return OK;
}
