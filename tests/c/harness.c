/* The C API from C: the whole lifecycle on a bundle (argv[1], tests/fixtures/tiny.rsmt), every
 * error path, batches against single steps and advances, save/restore, the four conventions
 * (converted here from the formulas in src/convention.rs's docs, independently of the library),
 * retargeting to a user rig, and bringing a character to a target. Prints "N passed, M failed";
 * exits 0 only when nothing failed.
 * C11; includes only rsmt.h (and the C library). */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rsmt.h"

static int passed = 0, failed = 0;

static const char *last_error(void) {
    static char buf[2048];
    size_t needed = 0;
    buf[0] = 0;
    rsmt_last_error(buf, sizeof buf, &needed);
    return buf;
}

#define CHECK(c)                                                                              \
    do {                                                                                      \
        if (c) {                                                                              \
            passed++;                                                                         \
        } else {                                                                              \
            failed++;                                                                         \
            printf("FAILED %s:%d: %s\n    (last error: %s)\n", __FILE__, __LINE__, #c,        \
                   last_error());                                                             \
        }                                                                                     \
    } while (0)

#define OK(call) CHECK((call) == RSMT_STATUS_OK)
#define FAILS(call, status) CHECK((call) == (status))

static rsmt_model model;
static rsmt_model_info info;
static size_t N; /* pose floats */

static float max_diff(const float *a, const float *b, size_t n) {
    float m = 0.0f;
    for (size_t i = 0; i < n; i++) {
        float d = fabsf(a[i] - b[i]);
        if (d > m || d != d) m = d != d ? INFINITY : d;
    }
    return m;
}

static int all_finite(const float *p, size_t n) {
    for (size_t i = 0; i < n; i++)
        if (!isfinite(p[i])) return 0;
    return 1;
}

static int all_equal_to(const float *p, size_t n, float v) {
    for (size_t i = 0; i < n; i++)
        if (p[i] != v) return 0;
    return 1;
}

static rsmt_character_desc char_desc(uint64_t seed, uint32_t convention) {
    rsmt_character_desc d;
    memset(&d, 0xAB, sizeof d);
    d.struct_size = (uint32_t)sizeof d;
    if (rsmt_character_desc_default(&d) != RSMT_STATUS_OK) printf("desc_default failed\n");
    d.seed = seed;
    d.convention = convention;
    return d;
}

static rsmt_character make(uint64_t seed, uint32_t convention) {
    rsmt_character c = 0;
    rsmt_character_desc d = char_desc(seed, convention);
    CHECK(rsmt_create_character(model, &d, &c) == RSMT_STATUS_OK && c != 0);
    return c;
}

static rsmt_target_desc target_desc(const float *target, float seconds) {
    rsmt_target_desc d;
    memset(&d, 0xCD, sizeof d);
    d.struct_size = (uint32_t)sizeof d;
    if (rsmt_target_desc_default(&d) != RSMT_STATUS_OK) printf("target_desc_default failed\n");
    d.target = target;
    d.pose_floats = (uint32_t)N;
    d.seconds = seconds;
    return d;
}

static uint32_t step(rsmt_character c, float *out) {
    uint32_t f = 0;
    CHECK(rsmt_step(c, out, N, &f) == RSMT_STATUS_OK);
    return f;
}

static unsigned char *save(rsmt_character c, size_t *len) {
    size_t needed = 0;
    unsigned char *buf;
    CHECK(rsmt_save_state(c, NULL, 0, &needed) == RSMT_STATUS_OK && needed > 0);
    buf = (unsigned char *)malloc(needed);
    CHECK(rsmt_save_state(c, buf, needed, len) == RSMT_STATUS_OK && *len == needed);
    return buf;
}

/* --- conventions, from the formulas in src/convention.rs's docs ------------------------- */
static void conv_pos(uint32_t conv, const float *in, float *out) {
    float x = in[0], y = in[1], z = in[2];
    switch (conv) {
    case RSMT_CONVENTION_UNITY: out[0] = -x; out[1] = y; out[2] = z; break;
    case RSMT_CONVENTION_UNREAL: out[0] = 100.0f * z; out[1] = -100.0f * x; out[2] = 100.0f * y; break;
    default: out[0] = x; out[1] = y; out[2] = z; break;
    }
}
static void conv_quat(uint32_t conv, const float *in, float *out) {
    float x = in[0], y = in[1], z = in[2], w = in[3];
    switch (conv) {
    case RSMT_CONVENTION_UNITY: out[0] = x; out[1] = -y; out[2] = -z; out[3] = w; break;
    case RSMT_CONVENTION_UNREAL: out[0] = -z; out[1] = x; out[2] = -y; out[3] = w; break;
    default: out[0] = x; out[1] = y; out[2] = z; out[3] = w; break;
    }
}
/* Inverses. */
static void unconv_pos(uint32_t conv, const float *in, float *out) {
    float a = in[0], b = in[1], c = in[2];
    switch (conv) {
    case RSMT_CONVENTION_UNITY: out[0] = -a; out[1] = b; out[2] = c; break;
    case RSMT_CONVENTION_UNREAL: out[0] = -b / 100.0f; out[1] = c / 100.0f; out[2] = a / 100.0f; break;
    default: out[0] = a; out[1] = b; out[2] = c; break;
    }
}
static void unconv_quat(uint32_t conv, const float *in, float *out) {
    float a = in[0], b = in[1], c = in[2], w = in[3];
    switch (conv) {
    case RSMT_CONVENTION_UNITY: out[0] = a; out[1] = -b; out[2] = -c; out[3] = w; break;
    case RSMT_CONVENTION_UNREAL: out[0] = b; out[1] = -c; out[2] = -a; out[3] = w; break;
    default: out[0] = a; out[1] = b; out[2] = c; out[3] = w; break;
    }
}
static void pose_to_engine(uint32_t conv, const float *in, float *out) {
    conv_pos(conv, in, out);
    conv_quat(conv, in + 3, out + 3);
    conv_pos(conv, in + 7, out + 7);
    for (size_t o = 10; o + 4 <= N; o += 4) conv_quat(conv, in + o, out + o);
}
static void pose_from_engine(uint32_t conv, const float *in, float *out) {
    unconv_pos(conv, in, out);
    unconv_quat(conv, in + 3, out + 3);
    unconv_pos(conv, in + 7, out + 7);
    for (size_t o = 10; o + 4 <= N; o += 4) unconv_quat(conv, in + o, out + o);
}

/* ------------------------------------------------------------------------------------- */

static void test_model_queries(void) {
    char buf[256];
    size_t needed = 0;
    int32_t parents[256];
    CHECK(info.joint_count > 0 && info.pose_floats == 10 + 4 * info.joint_count);
    CHECK(info.fps > 0.0f && info.min_duration_frames <= info.max_duration_frames);
    CHECK(info.style_count >= 1 && info.start_count >= 1);
    OK(rsmt_get_model_style_name(model, 0, buf, sizeof buf, &needed));
    CHECK(strcmp(buf, "neutral") == 0);
    OK(rsmt_get_model_start_name(model, 0, buf, sizeof buf, &needed));
    CHECK(strcmp(buf, "walk") == 0);
    OK(rsmt_get_model_joint_name(model, 0, buf, sizeof buf, &needed));
    CHECK(needed == strlen(buf) + 1);
    OK(rsmt_get_model_joint_parents(model, parents, 256, &needed));
    CHECK(needed == info.joint_count && parents[0] == -1);
    OK(rsmt_get_model_licence(model, buf, sizeof buf, &needed));
    CHECK(rsmt_abi_version() == RSMT_ABI_VERSION);
}

/* The lifecycle, and a character brought to a target: ARRIVED after exactly the planned frames. */
static void test_lifecycle_and_arrival(void) {
    rsmt_style style = 0;
    rsmt_character c = 0;
    rsmt_character_desc d = char_desc(7, RSMT_CONVENTION_NATIVE);
    float *cur = (float *)calloc(N, sizeof(float));
    float *out = (float *)calloc(N, sizeof(float));
    float *target = (float *)calloc(N, sizeof(float));
    float dp[3], dr[4];
    uint32_t flags = 0, left = 0, planned;
    rsmt_target_desc t;
    float seconds = 1.1f;

    CHECK(d.convention == RSMT_CONVENTION_NATIVE && d.noise_scale == 1.0f && d.style == 0);
    CHECK(d.start_name == NULL && d.history == NULL && d.history_frames == 0);
    OK(rsmt_get_builtin_style(model, "neutral", &style));
    d.style = style;
    d.start_name = "walk";
    OK(rsmt_create_character(model, &d, &c));
    OK(rsmt_destroy_style(style)); /* the character holds its own reference */

    CHECK(step(c, cur) == RSMT_FLAG_HOLDING);
    CHECK(all_finite(cur, N));
    memcpy(target, cur, N * sizeof(float));
    target[2] += 1.2f; /* 1.2 m forward (native +Z) */
    t = target_desc(target, seconds);
    t.flags = RSMT_TARGET_USE_ROOT_VELOCITY;
    t.root_velocity[0] = 0.0f;
    t.root_velocity[1] = 0.0f;
    t.root_velocity[2] = 1.0f;
    OK(rsmt_set_target(c, &t));
    planned = (uint32_t)floor(seconds * info.fps + 0.5);
    OK(rsmt_get_frames_left(c, &left));
    CHECK(left == planned);
    for (uint32_t k = 0; k < planned; k++) {
        flags = step(c, out);
        if (k + 1 < planned)
            CHECK(flags == RSMT_FLAG_IN_TRANSITION);
        else
            CHECK(flags == RSMT_FLAG_ARRIVED);
        CHECK(all_finite(out, N));
    }
    OK(rsmt_get_frames_left(c, &left));
    CHECK(left == 0);
    OK(rsmt_get_root_motion(c, dp, dr));
    CHECK(all_finite(dp, 3) && all_finite(dr, 4));
    memcpy(cur, out, N * sizeof(float));
    CHECK(step(c, out) == RSMT_FLAG_HOLDING);
    CHECK(max_diff(cur, out, N) == 0.0f); /* holds the reached pose */
    OK(rsmt_get_root_motion(c, dp, NULL));
    CHECK(dp[0] == 0.0f && dp[1] == 0.0f && dp[2] == 0.0f);

    /* Clamped: a too-short duration. */
    t = target_desc(cur, 0.01f);
    OK(rsmt_set_target(c, &t));
    flags = step(c, out);
    CHECK(flags == (RSMT_FLAG_IN_TRANSITION | RSMT_FLAG_CLAMPED));
    OK(rsmt_get_frames_left(c, &left));
    CHECK(left == info.min_duration_frames - 1);

    /* advance: an engine at 90 Hz. */
    for (int k = 0; k < 9; k++) OK(rsmt_advance(c, 1.0f / 90.0f, out, N, &flags));
    CHECK(all_finite(out, N));
    OK(rsmt_advance(c, 0.0f, out, N, NULL));

    /* Engine-driven frames end the transition. */
    OK(rsmt_push_frame(c, cur, N));
    CHECK(step(c, out) == RSMT_FLAG_HOLDING && max_diff(out, cur, N) == 0.0f);

    OK(rsmt_destroy_character(c));
    FAILS(rsmt_destroy_character(c), RSMT_STATUS_STALE_HANDLE);
    OK(rsmt_destroy_character(0));
    free(cur);
    free(out);
    free(target);
}

/* Records `frames` poses of a transition: a clip and a start history. */
static float *record(uint64_t seed, uint32_t frames) {
    rsmt_character c = make(seed, RSMT_CONVENTION_NATIVE);
    float *clip = (float *)calloc((size_t)frames * N, sizeof(float));
    float *cur = (float *)calloc(N, sizeof(float));
    rsmt_target_desc t;
    step(c, cur);
    cur[0] += 0.5f;
    cur[2] += 2.0f;
    t = target_desc(cur, 2.5f);
    OK(rsmt_set_target(c, &t));
    for (uint32_t k = 0; k < frames; k++) step(c, clip + (size_t)k * N);
    OK(rsmt_destroy_character(c));
    free(cur);
    return clip;
}

static void test_styles(void) {
    uint32_t frames = 40;
    float *clip = record(3, frames);
    rsmt_clip_view v;
    rsmt_style s = 0, s2 = 0;
    rsmt_character c = make(1, RSMT_CONVENTION_NATIVE);
    float *out = (float *)calloc(N, sizeof(float));
    memset(&v, 0, sizeof v);
    v.struct_size = (uint32_t)sizeof v;
    v.frames = frames;
    v.pose_floats = (uint32_t)N;
    v.fps = info.fps;
    v.poses = clip;
    v.convention = RSMT_CONVENTION_NATIVE;
    OK(rsmt_create_style(model, &v, &s));
    CHECK(s != 0);
    OK(rsmt_set_style(c, s));
    OK(rsmt_destroy_style(s));
    v.fps = 2.0f * info.fps; /* resampled to half the frames */
    OK(rsmt_set_style_clip(c, &v));
    step(c, out);
    OK(rsmt_get_builtin_style(model, "neutral", &s2));
    OK(rsmt_set_style(c, s2));
    OK(rsmt_destroy_style(s2));
    OK(rsmt_destroy_character(c));
    free(clip);
    free(out);
}

/* Every error path, one broken argument at a time, on a character whose twin never sees them. */
static void test_errors(void) {
    rsmt_character a = make(5, RSMT_CONVENTION_UNITY), twin = make(5, RSMT_CONVENTION_UNITY);
    rsmt_character gone = make(6, RSMT_CONVENTION_NATIVE), h = 5;
    rsmt_style style = 0, dead = 0, sh = 5;
    float *cur = (float *)calloc(N, sizeof(float));
    float *bad = (float *)calloc(N, sizeof(float));
    float *out = (float *)calloc(N + 1, sizeof(float));
    float *out2 = (float *)calloc(N, sizeof(float));
    float *aligned = (float *)calloc(N + 2, sizeof(float));
    const float *misaligned = (const float *)(const void *)((const char *)aligned + 1);
    float *mis_out = (float *)(void *)((char *)aligned + 2);
    size_t P = 2u * info.phase_channels;
    float phase[64];
    float *clip = record(8, 20);
    unsigned char *before, *after, *blob2;
    size_t before_len = 0, after_len = 0, len2 = 0, needed = 0;
    uint32_t flags = 77;
    rsmt_target_desc good, t;
    rsmt_character_desc d;
    rsmt_clip_view v;
    unsigned char small[16];
    char msg[2048];

    OK(rsmt_destroy_character(gone));
    OK(rsmt_get_builtin_style(model, "neutral", &style));
    OK(rsmt_get_builtin_style(model, "neutral", &dead));
    OK(rsmt_destroy_style(dead));
    step(a, cur);
    step(twin, out2);
    cur[2] += 1.0f;
    for (size_t i = 0; i < 64; i++) phase[i] = 0.25f;
    before = save(a, &before_len);

    /* rsmt_set_target */
    good = target_desc(cur, 1.0f);
    FAILS(rsmt_set_target(a, NULL), RSMT_STATUS_NULL_ARGUMENT);
    t = good; t.struct_size = 0;
    FAILS(rsmt_set_target(a, &t), RSMT_STATUS_WRONG_SIZE);
    t = good; t.struct_size = 1000;
    FAILS(rsmt_set_target(a, &t), RSMT_STATUS_WRONG_SIZE);
    t = good; t.target = NULL;
    FAILS(rsmt_set_target(a, &t), RSMT_STATUS_NULL_ARGUMENT);
    t = good; t.pose_floats = (uint32_t)N - 4;
    FAILS(rsmt_set_target(a, &t), RSMT_STATUS_WRONG_SIZE);
    t = good; t.target = misaligned;
    FAILS(rsmt_set_target(a, &t), RSMT_STATUS_INVALID_ARGUMENT);
    memcpy(bad, cur, N * sizeof(float));
    bad[11] = NAN;
    t = good; t.target = bad;
    FAILS(rsmt_set_target(a, &t), RSMT_STATUS_NOT_FINITE);
    t = good; t.target_prev = bad;
    FAILS(rsmt_set_target(a, &t), RSMT_STATUS_NOT_FINITE);
    bad[11] = INFINITY;
    t = good; t.target = bad;
    FAILS(rsmt_set_target(a, &t), RSMT_STATUS_NOT_FINITE);
    t = good; t.seconds = 0.0f;
    FAILS(rsmt_set_target(a, &t), RSMT_STATUS_INVALID_ARGUMENT);
    t = good; t.seconds = -2.0f;
    FAILS(rsmt_set_target(a, &t), RSMT_STATUS_INVALID_ARGUMENT);
    t = good; t.seconds = NAN;
    FAILS(rsmt_set_target(a, &t), RSMT_STATUS_NOT_FINITE);
    t = good; t.flags = 0x10;
    FAILS(rsmt_set_target(a, &t), RSMT_STATUS_INVALID_ARGUMENT);
    t = good; t.flags = RSMT_TARGET_USE_ROOT_VELOCITY; t.target_prev = cur;
    FAILS(rsmt_set_target(a, &t), RSMT_STATUS_INVALID_ARGUMENT);
    t = good; t.flags = RSMT_TARGET_USE_ROOT_VELOCITY; t.root_velocity[0] = INFINITY;
    FAILS(rsmt_set_target(a, &t), RSMT_STATUS_NOT_FINITE);
    FAILS(rsmt_set_target(0, &good), RSMT_STATUS_NULL_HANDLE);
    FAILS(rsmt_set_target(gone, &good), RSMT_STATUS_STALE_HANDLE);
    FAILS(rsmt_set_target(model, &good), RSMT_STATUS_WRONG_HANDLE_KIND);
    FAILS(rsmt_set_target(style, &good), RSMT_STATUS_WRONG_HANDLE_KIND);
    FAILS(rsmt_set_target((rsmt_character)0x1234567, &good), RSMT_STATUS_STALE_HANDLE);

    /* rsmt_set_phase, rsmt_push_frame */
    FAILS(rsmt_set_phase(a, NULL, P), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_set_phase(a, phase, P + 1), RSMT_STATUS_WRONG_SIZE);
    FAILS(rsmt_set_phase(a, misaligned, P), RSMT_STATUS_INVALID_ARGUMENT);
    phase[0] = NAN;
    FAILS(rsmt_set_phase(a, phase, P), RSMT_STATUS_NOT_FINITE);
    phase[0] = 0.25f;
    FAILS(rsmt_set_phase(gone, phase, P), RSMT_STATUS_STALE_HANDLE);
    FAILS(rsmt_push_frame(a, NULL, N), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_push_frame(a, cur, N - 1), RSMT_STATUS_WRONG_SIZE);
    FAILS(rsmt_push_frame(a, bad, N), RSMT_STATUS_NOT_FINITE);
    FAILS(rsmt_push_frame(a, misaligned, N), RSMT_STATUS_INVALID_ARGUMENT);
    FAILS(rsmt_push_frame(style, cur, N), RSMT_STATUS_WRONG_HANDLE_KIND);

    /* rsmt_step, rsmt_advance: outputs untouched on error */
    for (size_t i = 0; i <= N; i++) out[i] = -3.0f;
    FAILS(rsmt_step(a, NULL, N, &flags), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_step(a, out, N + 1, &flags), RSMT_STATUS_WRONG_SIZE);
    FAILS(rsmt_step(a, out, 0, &flags), RSMT_STATUS_WRONG_SIZE);
    FAILS(rsmt_step(a, mis_out, N, &flags), RSMT_STATUS_INVALID_ARGUMENT);
    FAILS(rsmt_step(gone, out, N, &flags), RSMT_STATUS_STALE_HANDLE);
    FAILS(rsmt_advance(a, NAN, out, N, &flags), RSMT_STATUS_NOT_FINITE);
    FAILS(rsmt_advance(a, -1.0f, out, N, &flags), RSMT_STATUS_INVALID_ARGUMENT);
    FAILS(rsmt_advance(a, 0.1f, out, N - 1, &flags), RSMT_STATUS_WRONG_SIZE);
    CHECK(flags == 77 && all_equal_to(out, N + 1, -3.0f));
    FAILS(rsmt_get_root_motion(gone, out, NULL), RSMT_STATUS_STALE_HANDLE);
    FAILS(rsmt_get_root_motion(a, mis_out, NULL), RSMT_STATUS_INVALID_ARGUMENT);
    FAILS(rsmt_get_frames_left(a, NULL), RSMT_STATUS_NULL_ARGUMENT);

    /* styles */
    FAILS(rsmt_set_style(a, 0), RSMT_STATUS_NULL_HANDLE);
    FAILS(rsmt_set_style(a, dead), RSMT_STATUS_STALE_HANDLE);
    FAILS(rsmt_set_style(a, model), RSMT_STATUS_WRONG_HANDLE_KIND);
    FAILS(rsmt_get_builtin_style(model, "no-such-style", &sh), RSMT_STATUS_INVALID_ARGUMENT);
    rsmt_last_error(msg, sizeof msg, &needed);
    CHECK(strstr(msg, "no-such-style") != NULL && strstr(msg, "neutral") != NULL);
    FAILS(rsmt_get_builtin_style(model, NULL, &sh), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_get_builtin_style(model, "neutral", NULL), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_get_builtin_style(a, "neutral", &sh), RSMT_STATUS_WRONG_HANDLE_KIND);
    memset(&v, 0, sizeof v);
    v.struct_size = (uint32_t)sizeof v;
    v.frames = 20;
    v.pose_floats = (uint32_t)N;
    v.fps = info.fps;
    v.poses = clip;
    FAILS(rsmt_set_style_clip(a, NULL), RSMT_STATUS_NULL_ARGUMENT);
    v.struct_size = 4;
    FAILS(rsmt_set_style_clip(a, &v), RSMT_STATUS_WRONG_SIZE);
    FAILS(rsmt_create_style(model, &v, &sh), RSMT_STATUS_WRONG_SIZE);
    v.struct_size = (uint32_t)sizeof v;
    v.poses = NULL;
    FAILS(rsmt_set_style_clip(a, &v), RSMT_STATUS_NULL_ARGUMENT);
    v.poses = clip;
    v.pose_floats = (uint32_t)N + 4;
    FAILS(rsmt_set_style_clip(a, &v), RSMT_STATUS_WRONG_SIZE);
    v.pose_floats = (uint32_t)N;
    v.frames = 3;
    FAILS(rsmt_set_style_clip(a, &v), RSMT_STATUS_INVALID_ARGUMENT);
    FAILS(rsmt_create_style(model, &v, &sh), RSMT_STATUS_INVALID_ARGUMENT);
    v.frames = 20;
    v.fps = -30.0f;
    FAILS(rsmt_set_style_clip(a, &v), RSMT_STATUS_INVALID_ARGUMENT);
    v.fps = INFINITY;
    FAILS(rsmt_set_style_clip(a, &v), RSMT_STATUS_NOT_FINITE);
    v.fps = info.fps;
    v.convention = 7;
    FAILS(rsmt_set_style_clip(a, &v), RSMT_STATUS_INVALID_ARGUMENT);
    v.convention = RSMT_CONVENTION_NATIVE;
    clip[N + 5] = NAN;
    FAILS(rsmt_set_style_clip(a, &v), RSMT_STATUS_NOT_FINITE);
    FAILS(rsmt_create_style(model, &v, &sh), RSMT_STATUS_NOT_FINITE);
    clip[N + 5] = 0.0f;
    FAILS(rsmt_create_style(model, NULL, &sh), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_create_style(model, &v, NULL), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_create_style(0, &v, &sh), RSMT_STATUS_NULL_HANDLE);
    CHECK(sh == 5);

    /* save / restore */
    FAILS(rsmt_save_state(a, small, sizeof small, &needed), RSMT_STATUS_BUFFER_TOO_SMALL);
    CHECK(needed == before_len);
    FAILS(rsmt_save_state(a, NULL, 8, &needed), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_save_state(gone, NULL, 0, &needed), RSMT_STATUS_STALE_HANDLE);
    FAILS(rsmt_restore_state(a, NULL, before_len), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_restore_state(a, before, before_len - 1), RSMT_STATUS_INVALID_ARGUMENT);
    FAILS(rsmt_restore_state(a, before, 0), RSMT_STATUS_INVALID_ARGUMENT);
    before[before_len / 2] ^= 0x01;
    FAILS(rsmt_restore_state(a, before, before_len), RSMT_STATUS_INVALID_ARGUMENT);
    before[before_len / 2] ^= 0x01;
    before[4] = 99;
    FAILS(rsmt_restore_state(a, before, before_len), RSMT_STATUS_VERSION_MISMATCH);
    before[4] = 1;

    /* creation */
    d = char_desc(1, RSMT_CONVENTION_NATIVE);
    FAILS(rsmt_create_character(model, NULL, &h), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_create_character(model, &d, NULL), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_create_character(0, &d, &h), RSMT_STATUS_NULL_HANDLE);
    FAILS(rsmt_create_character(style, &d, &h), RSMT_STATUS_WRONG_HANDLE_KIND);
    d.struct_size = 12;
    FAILS(rsmt_create_character(model, &d, &h), RSMT_STATUS_WRONG_SIZE);
    FAILS(rsmt_character_desc_default(&d), RSMT_STATUS_WRONG_SIZE);
    d = char_desc(1, 4);
    FAILS(rsmt_create_character(model, &d, &h), RSMT_STATUS_INVALID_ARGUMENT);
    d = char_desc(1, 0x7FFFFFFFu);
    FAILS(rsmt_create_character(model, &d, &h), RSMT_STATUS_INVALID_ARGUMENT);
    d = char_desc(1, 0);
    d.start_name = "jump";
    FAILS(rsmt_create_character(model, &d, &h), RSMT_STATUS_INVALID_ARGUMENT);
    d.history = clip;
    d.history_frames = 20;
    d.pose_floats = (uint32_t)N;
    FAILS(rsmt_create_character(model, &d, &h), RSMT_STATUS_INVALID_ARGUMENT);
    d.start_name = NULL;
    d.history_frames = 9;
    FAILS(rsmt_create_character(model, &d, &h), RSMT_STATUS_WRONG_SIZE);
    d.history_frames = 20;
    d.pose_floats = 14;
    FAILS(rsmt_create_character(model, &d, &h), RSMT_STATUS_WRONG_SIZE);
    d.pose_floats = (uint32_t)N;
    d.history = misaligned;
    FAILS(rsmt_create_character(model, &d, &h), RSMT_STATUS_INVALID_ARGUMENT);
    d.history = NULL;
    FAILS(rsmt_create_character(model, &d, &h), RSMT_STATUS_NULL_ARGUMENT);
    d = char_desc(1, 0);
    d.noise_scale = NAN;
    FAILS(rsmt_create_character(model, &d, &h), RSMT_STATUS_NOT_FINITE);
    d.noise_scale = -0.5f;
    FAILS(rsmt_create_character(model, &d, &h), RSMT_STATUS_INVALID_ARGUMENT);
    d.noise_scale = 1.0f;
    d.style = dead;
    FAILS(rsmt_create_character(model, &d, &h), RSMT_STATUS_STALE_HANDLE);
    CHECK(h == 5);
    FAILS(rsmt_character_desc_default(NULL), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_target_desc_default(NULL), RSMT_STATUS_NULL_ARGUMENT);

    /* last error: the two-call pattern */
    FAILS(rsmt_push_frame(a, NULL, N), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_last_error(NULL, 0, &needed), RSMT_STATUS_BUFFER_TOO_SMALL);
    CHECK(needed > 1);
    OK(rsmt_last_error(msg, sizeof msg, &needed));
    CHECK(strstr(msg, "pose") != NULL);
    CHECK(strcmp(rsmt_status_string(RSMT_STATUS_PARTIAL), "some items of a batched call failed") == 0);

    /* Nothing changed: same state, and the same valid calls give the same motion. */
    after = save(a, &after_len);
    CHECK(after_len == before_len && memcmp(before, after, before_len) == 0);
    free(after);
    OK(rsmt_set_phase(a, phase, P));
    OK(rsmt_set_phase(twin, phase, P));
    OK(rsmt_set_target(a, &good));
    OK(rsmt_set_target(twin, &good));
    for (int k = 0; k < 35; k++) {
        uint32_t fa = step(a, out), fb = step(twin, out2);
        CHECK(fa == fb && max_diff(out, out2, N) == 0.0f);
    }
    after = save(a, &after_len);
    blob2 = save(twin, &len2);
    CHECK(after_len == len2 && memcmp(after, blob2, len2) == 0);

    free(after);
    free(blob2);
    free(before);
    OK(rsmt_destroy_style(style));
    OK(rsmt_destroy_character(a));
    OK(rsmt_destroy_character(twin));
    free(cur);
    free(bad);
    free(out);
    free(out2);
    free(aligned);
    free(clip);
}

static void test_batch(void) {
    enum { K = 5 };
    rsmt_character single[K], batch[K];
    float *cur = (float *)calloc(N, sizeof(float));
    float *one = (float *)calloc(N, sizeof(float));
    float *outs = (float *)calloc(K * (N + 1), sizeof(float));
    uint32_t flags[K];
    rsmt_status st[K];
    float worst = 0.0f;
    rsmt_character mixed[4];
    rsmt_character gone = make(77, 0);
    OK(rsmt_destroy_character(gone));
    for (int i = 0; i < K; i++) {
        uint32_t conv = (uint32_t)(i % 4);
        single[i] = make((uint64_t)i, conv);
        batch[i] = make((uint64_t)i, conv);
        step(single[i], cur);
        step(batch[i], one);
        if (i == K - 1) continue; /* holds */
        {
            float native[512], moved[512];
            rsmt_target_desc t;
            pose_from_engine(conv, cur, native);
            native[0] += 0.3f * (float)i;
            native[2] += 1.5f;
            pose_to_engine(conv, native, moved);
            t = target_desc(moved, 0.5f + 0.25f * (float)i);
            OK(rsmt_set_target(single[i], &t));
            OK(rsmt_set_target(batch[i], &t));
        }
    }
    for (int frame = 0; frame < 45; frame++) {
        OK(rsmt_step_batch(batch, K, outs, N + 1, flags, st));
        for (int i = 0; i < K; i++) {
            float a[512], b[512], d;
            uint32_t f = step(single[i], one);
            CHECK(f == flags[i] && st[i] == RSMT_STATUS_OK);
            pose_from_engine((uint32_t)(i % 4), one, a);
            pose_from_engine((uint32_t)(i % 4), outs + (size_t)i * (N + 1), b);
            d = max_diff(a, b, N);
            if (d > worst) worst = d;
        }
    }
    printf("batch vs single, %d characters x 45 frames: max |difference| %.3g\n", K, worst);
    CHECK(worst <= 1e-5f);

    /* A stale and a duplicate entry fail alone; the others step. */
    mixed[0] = batch[0];
    mixed[1] = gone;
    mixed[2] = batch[1];
    mixed[3] = batch[0];
    for (size_t i = 0; i < 4 * (N + 1); i++) outs[i] = -9.0f;
    FAILS(rsmt_step_batch(mixed, 4, outs, N + 1, flags, st), RSMT_STATUS_PARTIAL);
    CHECK(st[0] == RSMT_STATUS_OK && st[1] == RSMT_STATUS_STALE_HANDLE && st[2] == RSMT_STATUS_OK &&
          st[3] == RSMT_STATUS_INVALID_ARGUMENT);
    CHECK(flags[0] != 0 && flags[1] == 0 && flags[2] != 0 && flags[3] == 0);
    CHECK(all_equal_to(outs + (N + 1), N + 1, -9.0f) && all_finite(outs, N));
    CHECK(outs[N] == -9.0f); /* past the pose */
    FAILS(rsmt_step_batch(&gone, 1, outs, N, NULL, NULL), RSMT_STATUS_STALE_HANDLE);
    FAILS(rsmt_step_batch(batch, 2, outs, N - 1, flags, st), RSMT_STATUS_WRONG_SIZE);
    CHECK(st[0] == RSMT_STATUS_WRONG_SIZE && st[1] == RSMT_STATUS_WRONG_SIZE);
    FAILS(rsmt_step_batch(NULL, 2, outs, N, NULL, NULL), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_step_batch(batch, 2, NULL, N, NULL, NULL), RSMT_STATUS_NULL_ARGUMENT);
    OK(rsmt_step_batch(NULL, 0, NULL, 0, NULL, NULL));

    for (int i = 0; i < K; i++) {
        OK(rsmt_destroy_character(single[i]));
        OK(rsmt_destroy_character(batch[i]));
    }
    free(cur);
    free(one);
    free(outs);
}

/* rsmt_advance_batch (ABI 1.5) against rsmt_advance one by one: four characters in the four
 * conventions (one holding, one with its clock half a frame ahead, so that some calls step
 * some and not others) on an uneven engine clock; then its failures and argument errors. */
static void test_advance_batch(void) {
    enum { K = 4 };
    static const float dts[] = {1.0f / 60.0f, 1.0f / 144.0f, 0.0f, 0.1f, 1.0f / 30.0f, 0.05f};
    rsmt_character single[K], batch[K], mixed[3];
    float *cur = (float *)calloc(N, sizeof(float));
    float *one = (float *)calloc(N, sizeof(float));
    float *outs = (float *)calloc(K * (N + 1), sizeof(float));
    uint32_t flags[K], arrived = 0;
    rsmt_status st[K];
    float worst = 0.0f;
    unsigned char *blobs[K];
    size_t lens[K];
    rsmt_character gone = make(78, 0);
    OK(rsmt_destroy_character(gone));
    for (int i = 0; i < K; i++) {
        uint32_t conv = (uint32_t)i;
        single[i] = make((uint64_t)i + 40, conv);
        batch[i] = make((uint64_t)i + 40, conv);
        OK(rsmt_get_pose(single[i], cur, N));
        if (i == K - 1) continue; /* holds */
        {
            float native[512], moved[512];
            rsmt_target_desc t;
            pose_from_engine(conv, cur, native);
            native[2] += 1.0f + 0.4f * (float)i;
            pose_to_engine(conv, native, moved);
            t = target_desc(moved, 0.6f + 0.3f * (float)i);
            OK(rsmt_set_target(single[i], &t));
            OK(rsmt_set_target(batch[i], &t));
        }
    }
    OK(rsmt_advance(single[1], 0.45f / info.fps, one, N, NULL));
    OK(rsmt_advance(batch[1], 0.45f / info.fps, one, N, NULL));
    for (int frame = 0; frame < 100; frame++) {
        float dt = dts[frame % 6];
        OK(rsmt_advance_batch(batch, K, dt, outs, N + 1, flags, st));
        for (int i = 0; i < K; i++) {
            float a[512], b[512], d;
            uint32_t f = 0;
            OK(rsmt_advance(single[i], dt, one, N, &f));
            CHECK(f == flags[i] && st[i] == RSMT_STATUS_OK);
            if (f & RSMT_FLAG_ARRIVED) arrived++;
            pose_from_engine((uint32_t)i, one, a);
            pose_from_engine((uint32_t)i, outs + (size_t)i * (N + 1), b);
            d = max_diff(a, b, N);
            if (d > worst) worst = d;
        }
    }
    printf("advance_batch vs advance, %d characters x 100 engine frames: max |difference| %.3g\n",
           K, worst);
    CHECK(worst <= 1e-5f);
    CHECK(arrived == K - 1);

    /* Argument errors write nothing and change nothing. */
    for (int i = 0; i < K; i++) blobs[i] = save(batch[i], &lens[i]);
    for (size_t i = 0; i < K * (N + 1); i++) outs[i] = -9.0f;
    for (int i = 0; i < K; i++) {
        flags[i] = 77;
        st[i] = RSMT_STATUS_PANIC;
    }
    FAILS(rsmt_advance_batch(batch, K, NAN, outs, N + 1, flags, st), RSMT_STATUS_NOT_FINITE);
    FAILS(rsmt_advance_batch(batch, K, INFINITY, outs, N + 1, flags, st), RSMT_STATUS_NOT_FINITE);
    FAILS(rsmt_advance_batch(batch, K, -0.1f, outs, N + 1, flags, st),
          RSMT_STATUS_INVALID_ARGUMENT);
    FAILS(rsmt_advance_batch(NULL, 2, 0.1f, outs, N, NULL, NULL), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_advance_batch(batch, 2, 0.1f, NULL, N, NULL, NULL), RSMT_STATUS_NULL_ARGUMENT);
    CHECK(all_equal_to(outs, K * (N + 1), -9.0f));
    CHECK(flags[0] == 77 && st[0] == RSMT_STATUS_PANIC && flags[K - 1] == 77);
    for (int i = 0; i < K; i++) {
        size_t len = 0;
        unsigned char *now = save(batch[i], &len);
        CHECK(len == lens[i] && memcmp(now, blobs[i], len) == 0);
        free(now);
        free(blobs[i]);
    }
    OK(rsmt_advance_batch(NULL, 0, 0.1f, NULL, 0, NULL, NULL));

    /* A stale and a duplicate entry fail alone; the other advances. */
    mixed[0] = batch[0];
    mixed[1] = gone;
    mixed[2] = batch[0];
    FAILS(rsmt_advance_batch(mixed, 3, 0.1f, outs, N + 1, flags, st), RSMT_STATUS_PARTIAL);
    CHECK(st[0] == RSMT_STATUS_OK && st[1] == RSMT_STATUS_STALE_HANDLE &&
          st[2] == RSMT_STATUS_INVALID_ARGUMENT);
    CHECK(flags[0] != 0 && flags[1] == 0 && flags[2] == 0);
    CHECK(all_finite(outs, N) && all_equal_to(outs + (N + 1), 2 * (N + 1), -9.0f));
    CHECK(outs[N] == -9.0f); /* past the pose */
    FAILS(rsmt_advance_batch(&gone, 1, 0.1f, outs, N, NULL, NULL), RSMT_STATUS_STALE_HANDLE);
    FAILS(rsmt_advance_batch(batch, 2, 0.1f, outs, N - 1, flags, st), RSMT_STATUS_WRONG_SIZE);
    CHECK(st[0] == RSMT_STATUS_WRONG_SIZE && st[1] == RSMT_STATUS_WRONG_SIZE);

    for (int i = 0; i < K; i++) {
        OK(rsmt_destroy_character(single[i]));
        OK(rsmt_destroy_character(batch[i]));
    }
    free(cur);
    free(one);
    free(outs);
}

static void test_save_restore(void) {
    rsmt_character a = make(21, RSMT_CONVENTION_UNREAL), b = make(22, RSMT_CONVENTION_UNREAL);
    float *cur = (float *)calloc(N, sizeof(float));
    float *rest = (float *)calloc(30 * N, sizeof(float));
    float *again = (float *)calloc(N, sizeof(float));
    unsigned char *blob;
    size_t len = 0;
    rsmt_target_desc t;
    step(a, cur);
    cur[0] += 150.0f; /* Unreal: 1.5 m forward along +X, in cm */
    t = target_desc(cur, 1.0f);
    OK(rsmt_set_target(a, &t));
    for (int k = 0; k < 8; k++) step(a, again);
    blob = save(a, &len);
    for (int k = 0; k < 30; k++) step(a, rest + (size_t)k * N);
    OK(rsmt_restore_state(b, blob, len));
    for (int k = 0; k < 30; k++) {
        step(b, again);
        CHECK(max_diff(again, rest + (size_t)k * N, N) == 0.0f);
    }
    /* And back into the first character. */
    OK(rsmt_restore_state(a, blob, len));
    step(a, again);
    CHECK(max_diff(again, rest, N) == 0.0f);
    free(blob);
    free(cur);
    free(rest);
    free(again);
    OK(rsmt_destroy_character(a));
    OK(rsmt_destroy_character(b));
}

/* Each convention: the same start and target given in the convention move as native does;
 * a pushed pose round-trips; root motion comes in the engine's axes. */
static void test_conventions(void) {
    uint32_t frames = 12;
    float *hist = record(31, frames);
    float *conv_hist = (float *)calloc((size_t)frames * N, sizeof(float));
    float *target = (float *)calloc(N, sizeof(float));
    float *want = (float *)calloc(25 * N, sizeof(float));
    float *out = (float *)calloc(N, sizeof(float));
    float *back = (float *)calloc(N, sizeof(float));
    float *t_conv = (float *)calloc(N, sizeof(float));
    float want_dp[3], want_dr[4];
    rsmt_character_desc d = char_desc(9, RSMT_CONVENTION_NATIVE);
    rsmt_character nat = 0;
    rsmt_target_desc t;
    d.history = hist;
    d.history_frames = frames;
    d.pose_floats = (uint32_t)N;
    OK(rsmt_create_character(model, &d, &nat));
    step(nat, target);
    target[2] += 1.0f;
    t = target_desc(target, 0.8f);
    OK(rsmt_set_target(nat, &t));
    for (int k = 0; k < 25; k++) step(nat, want + (size_t)k * N);
    OK(rsmt_get_root_motion(nat, want_dp, want_dr));
    for (uint32_t conv = 0; conv < 4; conv++) {
        rsmt_character c = 0;
        float worst = 0.0f, dp[3], dr[4], ndp[3], ndr[4];
        float tol = conv == RSMT_CONVENTION_UNREAL ? 1e-4f : 1e-6f;
        for (uint32_t f = 0; f < frames; f++)
            pose_to_engine(conv, hist + (size_t)f * N, conv_hist + (size_t)f * N);
        d = char_desc(9, conv);
        d.history = conv_hist;
        d.history_frames = frames;
        d.pose_floats = (uint32_t)N;
        OK(rsmt_create_character(model, &d, &c));
        step(c, out); /* holding: the newest history pose, converted back */
        CHECK(max_diff(out, conv_hist + (size_t)(frames - 1) * N, N) <= tol * 100.0f);
        pose_to_engine(conv, target, t_conv);
        t = target_desc(t_conv, 0.8f);
        OK(rsmt_set_target(c, &t));
        for (int k = 0; k < 25; k++) {
            step(c, out);
            pose_from_engine(conv, out, back);
            {
                float e = max_diff(back, want + (size_t)k * N, N);
                if (e > worst) worst = e;
            }
        }
        printf("convention %u: max |difference| from native %.3g\n", conv, worst);
        CHECK(worst <= 1e-4f);
        OK(rsmt_get_root_motion(c, dp, dr));
        unconv_pos(conv, dp, ndp);
        unconv_quat(conv, dr, ndr);
        CHECK(max_diff(ndp, want_dp, 3) <= 1e-4f && max_diff(ndr, want_dr, 4) <= 1e-4f);
        /* A pushed pose comes back from a holding step. */
        OK(rsmt_push_frame(c, t_conv, N));
        step(c, out);
        CHECK(max_diff(out, t_conv, N) <= tol * 100.0f);
        OK(rsmt_destroy_character(c));
    }
    OK(rsmt_destroy_character(nat));
    free(hist);
    free(conv_hist);
    free(target);
    free(want);
    free(out);
    free(back);
    free(t_conv);
}

/* ABI 1.5 renamed the getters without a verb (rsmt_model_joint_name -> rsmt_get_model_joint_name,
 * ...); their ABI 1.0 names stay, deprecated, until ABI 2, and answer as the new names do. */
#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wdeprecated-declarations"
#endif
static void check_old_retarget_name(rsmt_retarget rt, uint32_t bones) {
    int32_t a = 7, b = 7;
    for (uint32_t k = 0; k < bones; k++) {
        OK(rsmt_get_retarget_bone_joint(rt, k, &a));
        OK(rsmt_retarget_bone_joint(rt, k, &b));
        CHECK(a == b);
    }
    FAILS(rsmt_retarget_bone_joint(rt, bones, &b), RSMT_STATUS_INVALID_ARGUMENT);
}

static void test_api_1_5(void) {
    typedef rsmt_status (*indexed)(rsmt_model, uint32_t, char *, size_t, size_t *);
    typedef rsmt_status (*whole)(rsmt_model, char *, size_t, size_t *);
    const indexed new_indexed[3] = {rsmt_get_model_joint_name, rsmt_get_model_style_name,
                                    rsmt_get_model_start_name};
    const indexed old_indexed[3] = {rsmt_model_joint_name, rsmt_model_style_name,
                                    rsmt_model_start_name};
    const uint32_t counts[3] = {info.joint_count, info.style_count, info.start_count};
    const whole new_whole[2] = {rsmt_get_model_name, rsmt_get_model_licence};
    const whole old_whole[2] = {rsmt_model_name, rsmt_model_licence};
    char a[256], b[256];
    size_t na = 0, nb = 0;
    int32_t pa[256], pb[256];
    float *oa = (float *)calloc(3 * info.joint_count, sizeof(float));
    float *ob = (float *)calloc(3 * info.joint_count, sizeof(float));
    CHECK(RSMT_ABI_VERSION_MINOR >= 5 && (rsmt_abi_version() & 0xFFFFu) >= RSMT_ABI_VERSION_MINOR);
    for (int f = 0; f < 3; f++) {
        for (uint32_t i = 0; i < counts[f]; i++) {
            OK(new_indexed[f](model, i, a, sizeof a, &na));
            OK(old_indexed[f](model, i, b, sizeof b, &nb));
            CHECK(na == nb && strcmp(a, b) == 0);
        }
        FAILS(old_indexed[f](model, counts[f], b, sizeof b, &nb), RSMT_STATUS_INVALID_ARGUMENT);
    }
    for (int f = 0; f < 2; f++) {
        OK(new_whole[f](model, a, sizeof a, &na));
        OK(old_whole[f](model, b, sizeof b, &nb));
        CHECK(na == nb && strcmp(a, b) == 0);
        FAILS(old_whole[f](model, b, 2, &nb), RSMT_STATUS_BUFFER_TOO_SMALL);
    }
    OK(rsmt_get_model_joint_parents(model, pa, 256, &na));
    OK(rsmt_model_joint_parents(model, pb, 256, &nb));
    CHECK(na == nb && memcmp(pa, pb, na * sizeof pa[0]) == 0);
    OK(rsmt_get_model_joint_offsets(model, RSMT_CONVENTION_UNREAL, oa, 3 * info.joint_count, &na));
    OK(rsmt_model_joint_offsets(model, RSMT_CONVENTION_UNREAL, ob, 3 * info.joint_count, &nb));
    CHECK(na == nb && memcmp(oa, ob, na * sizeof oa[0]) == 0);
    FAILS(rsmt_model_joint_offsets(model, 9, ob, na, NULL), RSMT_STATUS_INVALID_ARGUMENT);
    free(oa);
    free(ob);
}
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif

/* Retargeting: a rig of the model's joints under a "root" bone (all bones pointing +Y, so
 * nothing lines up with the model's rest pose) plus a finger; its characters' poses map back
 * onto a plain character's. Then the error paths. */
static void test_retarget(void) {
    enum { MAXB = 130 };
    uint32_t J = info.joint_count, K = J + 2;
    char names[MAXB][64];
    const char *name_ptrs[MAXB];
    int32_t parents[MAXB], mparents[MAXB];
    float rot[4 * MAXB], off[3 * MAXB];
    size_t needed = 0;
    rsmt_rig_desc rd;
    rsmt_retarget rt = 0, bad = 0;
    rsmt_retarget_info ri;
    rsmt_character plain, rigged = 0;
    rsmt_character_desc d;
    rsmt_target_desc t;
    float *p = (float *)calloc(N, sizeof(float)), *back = (float *)calloc(N, sizeof(float));
    float *r, *tr, worst = 0.0f;
    int32_t joint = 7;
    if (K > MAXB) {
        CHECK(!"the harness handles rigs of at most 130 bones");
        return;
    }
    OK(rsmt_get_model_joint_parents(model, mparents, J, &needed));
    strcpy(names[0], "root");
    parents[0] = -1;
    for (uint32_t j = 0; j < J; j++) {
        OK(rsmt_get_model_joint_name(model, j, names[j + 1], sizeof names[0], &needed));
        parents[j + 1] = mparents[j] + 1;
    }
    strcpy(names[K - 1], "finger");
    parents[K - 1] = (int32_t)J;
    for (uint32_t k = 0; k < K; k++) {
        name_ptrs[k] = names[k];
        rot[4 * k] = rot[4 * k + 1] = rot[4 * k + 2] = 0.0f;
        rot[4 * k + 3] = 1.0f;
        off[3 * k] = off[3 * k + 2] = 0.0f;
        off[3 * k + 1] = k == 1 ? 1.0f : (k == 0 ? 0.0f : 0.1f);
    }
    memset(&rd, 0xEE, sizeof rd);
    rd.struct_size = (uint32_t)sizeof rd;
    OK(rsmt_rig_desc_default(&rd));
    CHECK(rd.bone_count == 0 && rd.scale == 0.0f && rd.pairs == NULL && rd.convention == 0);
    CHECK(rd.reference == RSMT_REFERENCE_AUTO);
    rd.bone_count = K;
    rd.bone_names = name_ptrs;
    rd.parents = parents;
    rd.rest_rotations = rot;
    rd.rest_offsets = off;
    OK(rsmt_create_retarget(model, &rd, &rt));
    memset(&ri, 0, sizeof ri);
    ri.struct_size = (uint32_t)sizeof ri;
    OK(rsmt_get_retarget_info(rt, &ri));
    CHECK(ri.bone_count == K && ri.pose_floats == 10 + 4 * K && ri.matched_bones == J && ri.hips_bone == 1);
    CHECK(ri.reference == RSMT_REFERENCE_UPRIGHT || ri.reference == RSMT_REFERENCE_MODEL_REST);
    {
        /* each reference on request; an ABI 1.1 desc (it ended after `scale` and its padding)
           gets the default, an ABI 1.1 info is not written past its end */
        rsmt_retarget other = 0;
        rsmt_retarget_info old_ri;
        uint32_t want;
        for (want = RSMT_REFERENCE_UPRIGHT; want <= RSMT_REFERENCE_MODEL_REST; want++) {
            rd.reference = want;
            OK(rsmt_create_retarget(model, &rd, &other));
            OK(rsmt_get_retarget_info(other, &ri));
            CHECK(ri.reference == want);
            OK(rsmt_destroy_retarget(other));
        }
        rd.reference = 9;
        other = 0;
        FAILS(rsmt_create_retarget(model, &rd, &other), RSMT_STATUS_INVALID_ARGUMENT);
        CHECK(other == 0);
        rd.struct_size = (uint32_t)offsetof(rsmt_rig_desc, reference);
        OK(rsmt_create_retarget(model, &rd, &other));
        memset(&old_ri, 0xEE, sizeof old_ri);
        old_ri.struct_size = (uint32_t)offsetof(rsmt_retarget_info, reference);
        OK(rsmt_get_retarget_info(other, &old_ri));
        CHECK(old_ri.bone_count == K && old_ri.reference == 0xEEEEEEEEu);
        OK(rsmt_destroy_retarget(other));
        rd.struct_size = (uint32_t)sizeof rd;
        rd.reference = RSMT_REFERENCE_AUTO;
        OK(rsmt_get_retarget_info(rt, &ri));
    }
    OK(rsmt_get_retarget_bone_joint(rt, 0, &joint));
    CHECK(joint == -1);
    OK(rsmt_get_retarget_bone_joint(rt, 1, &joint));
    CHECK(joint == 0);
    r = (float *)calloc(ri.pose_floats, sizeof(float));
    tr = (float *)calloc(ri.pose_floats, sizeof(float));
    plain = make(21, RSMT_CONVENTION_NATIVE);
    d = char_desc(21, RSMT_CONVENTION_NATIVE);
    d.retarget = rt;
    OK(rsmt_create_character(model, &d, &rigged));
    OK(rsmt_destroy_retarget(rt)); /* the character keeps the map; conversions need a handle */
    OK(rsmt_create_retarget(model, &rd, &rt));
    step(plain, p);
    OK(rsmt_step(rigged, r, ri.pose_floats, NULL));
    p[2] += 1.2f;
    t = target_desc(p, 0.7f);
    OK(rsmt_set_target(plain, &t));
    OK(rsmt_retarget_to_rig(rt, RSMT_CONVENTION_NATIVE, p, N, tr, ri.pose_floats));
    t = target_desc(tr, 0.7f);
    t.pose_floats = ri.pose_floats;
    OK(rsmt_set_target(rigged, &t));
    for (int k = 0; k < 25; k++) {
        uint32_t fp = step(plain, p), fr = 0;
        OK(rsmt_step(rigged, r, ri.pose_floats, &fr));
        CHECK(fp == fr);
        OK(rsmt_retarget_from_rig(rt, RSMT_CONVENTION_NATIVE, r, ri.pose_floats, back, N));
        {
            float e = max_diff(back, p, N);
            if (e > worst) worst = e;
        }
    }
    printf("retarget: max |difference| from the model's character %.3g\n", worst);
    CHECK(worst <= 1e-4f);
    /* errors */
    FAILS(rsmt_step(rigged, p, N, NULL), RSMT_STATUS_WRONG_SIZE);
    FAILS(rsmt_push_frame(rigged, p, N), RSMT_STATUS_WRONG_SIZE);
    FAILS(rsmt_retarget_to_rig(rt, RSMT_CONVENTION_NATIVE, p, N, tr, N), RSMT_STATUS_WRONG_SIZE);
    FAILS(rsmt_retarget_to_rig(rt, 77, p, N, tr, ri.pose_floats), RSMT_STATUS_INVALID_ARGUMENT);
    FAILS(rsmt_retarget_from_rig(rt, 0, NULL, ri.pose_floats, back, N), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_get_retarget_bone_joint(rt, K, &joint), RSMT_STATUS_INVALID_ARGUMENT);
    FAILS(rsmt_create_retarget(model, NULL, &bad), RSMT_STATUS_NULL_ARGUMENT);
    rd.rest_offsets = NULL;
    FAILS(rsmt_create_retarget(model, &rd, &bad), RSMT_STATUS_NULL_ARGUMENT);
    rd.rest_offsets = off;
    rot[7] = NAN;
    FAILS(rsmt_create_retarget(model, &rd, &bad), RSMT_STATUS_NOT_FINITE);
    rot[7] = 1.0f;
    rd.pair_count = 1;
    FAILS(rsmt_create_retarget(model, &rd, &bad), RSMT_STATUS_NULL_ARGUMENT);
    rd.pair_count = 0;
    parents[2] = 5;
    parents[5] = 2; /* a cycle */
    FAILS(rsmt_create_retarget(model, &rd, &bad), RSMT_STATUS_INVALID_ARGUMENT);
    CHECK(bad == 0);
    ri.struct_size = 8;
    FAILS(rsmt_get_retarget_info(rt, &ri), RSMT_STATUS_WRONG_SIZE);
    ri.struct_size = (uint32_t)sizeof ri;
    FAILS(rsmt_get_retarget_info(plain, &ri), RSMT_STATUS_WRONG_HANDLE_KIND);
    check_old_retarget_name(rt, K);
    OK(rsmt_destroy_retarget(rt));
    FAILS(rsmt_get_retarget_bone_joint(rt, 0, &joint), RSMT_STATUS_STALE_HANDLE);
    OK(rsmt_destroy_retarget(0));
    OK(rsmt_destroy_character(plain));
    OK(rsmt_destroy_character(rigged));
    free(p);
    free(back);
    free(r);
    free(tr);
}

/* ABI 1.4: reading and placing a character, the skeleton, pose conversion, arrival residuals,
 * preparing targets ahead of the step, far targets, zero quaternions, size queries, handles. */
static void test_api_1_4(void) {
    rsmt_character c = make(41, RSMT_CONVENTION_UNREAL), p = make(41, RSMT_CONVENTION_UNREAL);
    rsmt_character pair[2];
    float *pose = (float *)calloc(N, sizeof(float));
    float *out = (float *)calloc(N, sizeof(float));
    float *back = (float *)calloc(N, sizeof(float));
    float *ref = (float *)calloc(N, sizeof(float));
    float *offsets = (float *)calloc(3 * info.joint_count, sizeof(float));
    float *unity = (float *)calloc(3 * info.joint_count, sizeof(float));
    int32_t parents[128];
    size_t needed = 0;
    rsmt_arrival arr;
    rsmt_target_desc t;
    rsmt_status st[2];
    uint32_t flags = 0;
    float pos[3] = {250.0f, -120.0f, 0.0f}; /* Unreal: centimetres, +Z up */
    float yaw90[4] = {0.0f, 0.0f, 0.70710678f, 0.70710678f};
    float zero[4] = {0.0f, 0.0f, 0.0f, 0.0f};

    /* rsmt_get_pose: the newest pose, without stepping. */
    OK(rsmt_get_pose(c, pose, N));
    CHECK(step(c, out) == RSMT_FLAG_HOLDING && max_diff(pose, out, N) == 0.0f);
    FAILS(rsmt_get_pose(c, pose, N - 1), RSMT_STATUS_WRONG_SIZE);
    FAILS(rsmt_get_pose(c, NULL, N), RSMT_STATUS_NULL_ARGUMENT);

    /* rsmt_place_character: the root goes where asked, facing the given heading. */
    OK(rsmt_place_character(c, pos, yaw90));
    OK(rsmt_get_pose(c, pose, N));
    CHECK(fabsf(pose[0] - 250.0f) < 1e-3f && fabsf(pose[1] + 120.0f) < 1e-3f);
    CHECK(fabsf(fabsf(pose[5]) - 0.70710678f) < 1e-4f && fabsf(fabsf(pose[6]) - 0.70710678f) < 1e-4f);
    CHECK(max_diff(pose + 7, out + 7, N - 7) < 1e-4f); /* joints unchanged */
    FAILS(rsmt_place_character(c, pos, zero), RSMT_STATUS_INVALID_ARGUMENT);
    FAILS(rsmt_place_character(c, NULL, yaw90), RSMT_STATUS_NULL_ARGUMENT);

    /* Skeleton: offsets in any convention. */
    OK(rsmt_get_model_joint_offsets(model, RSMT_CONVENTION_NATIVE, NULL, 0, &needed));
    CHECK(needed == 3 * (size_t)info.joint_count);
    FAILS(rsmt_get_model_joint_offsets(model, RSMT_CONVENTION_NATIVE, offsets, 2, NULL),
          RSMT_STATUS_BUFFER_TOO_SMALL);
    OK(rsmt_get_model_joint_offsets(model, RSMT_CONVENTION_NATIVE, offsets, needed, NULL));
    OK(rsmt_get_model_joint_offsets(model, RSMT_CONVENTION_UNITY, unity, needed, NULL));
    for (uint32_t j = 0; j < info.joint_count; j++)
        CHECK(unity[3 * j] == -offsets[3 * j] && unity[3 * j + 1] == offsets[3 * j + 1]);
    OK(rsmt_get_model_joint_parents(model, parents, 128, NULL));
    CHECK(parents[0] == -1);
    FAILS(rsmt_get_model_joint_offsets(model, 9, offsets, needed, NULL), RSMT_STATUS_INVALID_ARGUMENT);

    /* rsmt_convert_pose against the harness's own formulas, and back. */
    OK(rsmt_convert_pose(RSMT_CONVENTION_UNREAL, RSMT_CONVENTION_NATIVE, pose, back, N));
    pose_from_engine(RSMT_CONVENTION_UNREAL, pose, ref);
    CHECK(max_diff(back, ref, N) < 1e-5f);
    OK(rsmt_convert_pose(RSMT_CONVENTION_NATIVE, RSMT_CONVENTION_UNREAL, back, back, N));
    CHECK(max_diff(back, pose, N) < 1e-3f);
    FAILS(rsmt_convert_pose(0, 1, pose, back, N - 1), RSMT_STATUS_WRONG_SIZE);
    FAILS(rsmt_convert_pose(0, 7, pose, back, N), RSMT_STATUS_INVALID_ARGUMENT);

    /* Arrival residuals: none before an arrival, then the numbers of the last pose. */
    memset(&arr, 0xEE, sizeof arr);
    arr.struct_size = (uint32_t)sizeof arr;
    OK(rsmt_get_arrival(c, &arr));
    CHECK(arr.arrived == 0 && arr.root_distance == 0.0f);
    memcpy(ref, pose, N * sizeof(float));
    ref[0] += 80.0f; /* 0.8 m forward (Unreal +X) */
    t = target_desc(ref, 0.6f);
    OK(rsmt_set_target(c, &t));
    OK(rsmt_set_target(p, &t)); /* p: the same target, prepared ahead */
    OK(rsmt_prepare_target(p));
    OK(rsmt_prepare_target(p)); /* nothing pending: nothing to do */
    for (int k = 0; k < 40 && !(flags & RSMT_FLAG_ARRIVED); k++) flags = step(c, out);
    CHECK(flags & RSMT_FLAG_ARRIVED);
    OK(rsmt_get_arrival(c, &arr));
    CHECK(arr.arrived == 1 && arr.struct_size == sizeof arr);
    CHECK(arr.root_distance >= 0.0f && arr.root_distance < 100.0f && isfinite(arr.root_distance));
    CHECK(arr.facing_error >= 0.0f && arr.facing_error <= 3.1416f);
    CHECK(arr.max_joint_angle >= 0.0f && arr.max_joint_angle <= 3.1416f && arr.joint < info.joint_count);
    arr.struct_size = 8;
    FAILS(rsmt_get_arrival(c, &arr), RSMT_STATUS_WRONG_SIZE);
    OK(rsmt_set_target(c, &t));
    arr.struct_size = (uint32_t)sizeof arr;
    OK(rsmt_get_arrival(c, &arr));
    CHECK(arr.arrived == 0); /* a new target clears it */
    FAILS(rsmt_place_character(c, pos, yaw90), RSMT_STATUS_INVALID_ARGUMENT); /* pending */

    /* A prepared target gives the poses of an unprepared one. */
    {
        rsmt_character q = make(41, RSMT_CONVENTION_UNREAL);
        OK(rsmt_place_character(q, pos, yaw90));
        OK(rsmt_set_target(q, &t));
        OK(rsmt_destroy_character(p));
        p = make(41, RSMT_CONVENTION_UNREAL);
        OK(rsmt_place_character(p, pos, yaw90));
        OK(rsmt_set_target(p, &t));
        pair[0] = p;
        pair[1] = c;
        OK(rsmt_prepare_batch(pair, 2, st));
        CHECK(st[0] == RSMT_STATUS_OK && st[1] == RSMT_STATUS_OK);
        for (int k = 0; k < 5; k++) {
            step(p, out);
            step(q, ref);
            CHECK(max_diff(out, ref, N) <= 1e-3f); /* cm in Unreal units: 1e-5 m */
        }
        OK(rsmt_destroy_character(q));
    }

    /* A target 90 km away in one second is moved within reach and flagged. */
    OK(rsmt_get_pose(p, ref, N));
    ref[0] += 9.0e6f;
    t = target_desc(ref, 1.0f);
    OK(rsmt_set_target(p, &t));
    flags = step(p, out);
    CHECK(flags & RSMT_FLAG_CLAMPED);
    for (int k = 0; k < 40 && !(flags & RSMT_FLAG_ARRIVED); k++) flags = step(p, out);
    OK(rsmt_get_arrival(p, &arr));
    CHECK(arr.arrived == 1);

    /* Zero quaternions are refused, naming the joint; other lengths are normalised. */
    OK(rsmt_get_pose(p, ref, N));
    memset(ref + 10 + 4 * 2, 0, 4 * sizeof(float));
    t = target_desc(ref, 1.0f);
    FAILS(rsmt_set_target(p, &t), RSMT_STATUS_INVALID_ARGUMENT);
    CHECK(strstr(last_error(), "joint 2") != NULL);
    FAILS(rsmt_push_frame(p, ref, N), RSMT_STATUS_INVALID_ARGUMENT);
    OK(rsmt_get_pose(p, ref, N));
    for (int k = 3; k < 7; k++) ref[k] *= 3.0f;
    t = target_desc(ref, 1.0f);
    OK(rsmt_set_target(p, &t));

    /* A size query is not an error and keeps the last message. */
    FAILS(rsmt_get_pose(p, NULL, N), RSMT_STATUS_NULL_ARGUMENT);
    {
        char before[2048];
        strcpy(before, last_error());
        needed = 0;
        OK(rsmt_save_state(p, NULL, 0, &needed));
        CHECK(needed > 0 && strcmp(before, last_error()) == 0);
    }

    /* Never-issued handles are stale; live ones of another kind are the wrong kind. */
    FAILS(rsmt_step(((uint64_t)3 << 56) | ((uint64_t)999 << 32) | 4242u, out, N, NULL),
          RSMT_STATUS_STALE_HANDLE);
    FAILS(rsmt_step(((uint64_t)1 << 56) | ((uint64_t)999 << 32) | 4242u, out, N, NULL),
          RSMT_STATUS_STALE_HANDLE);
    FAILS(rsmt_step((rsmt_character)model, out, N, NULL), RSMT_STATUS_WRONG_HANDLE_KIND);

    OK(rsmt_destroy_character(c));
    OK(rsmt_destroy_character(p));
    free(pose);
    free(out);
    free(back);
    free(ref);
    free(offsets);
    free(unity);
}

/* A model destroyed under a live character, then rsmt_destroy_all. */
static void test_teardown(const char *path) {
    rsmt_model m = 0;
    rsmt_style s = 0;
    rsmt_character c = 0;
    rsmt_character_desc d = char_desc(3, 0);
    float *out = (float *)calloc(N, sizeof(float));
    rsmt_target_desc t;
    uint32_t flags = 0, parts = 0;
    rsmt_batch_job job = 0;
    OK(rsmt_load_model(path, &m));
    OK(rsmt_get_builtin_style(m, "neutral", &s));
    OK(rsmt_create_character(m, &d, &c));
    step(c, out);
    OK(rsmt_destroy_model(m));
    FAILS(rsmt_create_character(m, &d, &c), RSMT_STATUS_STALE_HANDLE);
    OK(rsmt_set_style(c, s));
    out[2] += 0.5f;
    t = target_desc(out, 0.4f);
    OK(rsmt_set_target(c, &t));
    for (int k = 0; k < 12; k++) flags = step(c, out);
    CHECK(flags == RSMT_FLAG_ARRIVED);
    /* A prepared batch job goes too, and lets its character go. */
    OK(rsmt_create_batch_job(&job));
    OK(rsmt_prepare_step_job(job, &c, 1, N, &parts));
    OK(rsmt_destroy_all());
    FAILS(rsmt_run_job_part(job, 0), RSMT_STATUS_STALE_HANDLE);
    FAILS(rsmt_step(c, out, N, NULL), RSMT_STATUS_STALE_HANDLE);
    FAILS(rsmt_destroy_style(s), RSMT_STATUS_STALE_HANDLE);
    FAILS(rsmt_destroy_model(model), RSMT_STATUS_STALE_HANDLE);
    free(out);
}

/* Compact weights (ABI 1.3): the options struct, its errors, and f16/bf16 models whose poses
 * stay near the f32 model's but are not the same bits. */
static void test_compact_weights(const char *path) {
    rsmt_model_options o, bad;
    rsmt_model m = 0;
    rsmt_model_info mi;
    float *ref = (float *)calloc(N, sizeof(float));
    float *out = (float *)calloc(N, sizeof(float));
    FILE *f = fopen(path, "rb");
    unsigned char *bytes = NULL;
    long len = 0;
    const uint32_t formats[2] = {RSMT_WEIGHTS_F16, RSMT_WEIGHTS_BF16};

    memset(&o, 0xff, sizeof o);
    o.struct_size = (uint32_t)sizeof o;
    OK(rsmt_model_options_default(&o));
    CHECK(o.struct_size == sizeof o && o.weights == RSMT_WEIGHTS_F32);
    FAILS(rsmt_model_options_default(NULL), RSMT_STATUS_NULL_ARGUMENT);
    bad = o;
    bad.struct_size = 4;
    FAILS(rsmt_model_options_default(&bad), RSMT_STATUS_WRONG_SIZE);
    FAILS(rsmt_load_model_with_options(path, &bad, &m), RSMT_STATUS_WRONG_SIZE);
    bad = o;
    bad.weights = 7;
    FAILS(rsmt_load_model_with_options(path, &bad, &m), RSMT_STATUS_INVALID_ARGUMENT);
    CHECK(strstr(last_error(), "RSMT_WEIGHTS_") != NULL);
    FAILS(rsmt_load_model_with_options(path, NULL, &m), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_load_default_model_with_options(&bad, &m), RSMT_STATUS_INVALID_ARGUMENT);
    CHECK(m == 0);
    /* The model of main() is f32; a caller of ABI 1.2 (no `weights` field) is still served. */
    CHECK(info.weights == RSMT_WEIGHTS_F32);
    memset(&mi, 0, sizeof mi);
    mi.struct_size = (uint32_t)offsetof(rsmt_model_info, weights);
    mi.weights = 99;
    OK(rsmt_get_model_info(model, &mi));
    CHECK(mi.weights == 99 && mi.joint_count == info.joint_count);

    if (f) {
        fseek(f, 0, SEEK_END);
        len = ftell(f);
        fseek(f, 0, SEEK_SET);
        bytes = (unsigned char *)malloc((size_t)len);
        CHECK(fread(bytes, 1, (size_t)len, f) == (size_t)len);
        fclose(f);
    }
    CHECK(bytes != NULL);
    for (int k = 0; k < 2 && bytes; k++) {
        rsmt_character a = make(11, RSMT_CONVENTION_NATIVE), b = 0;
        rsmt_character_desc d = char_desc(11, RSMT_CONVENTION_NATIVE);
        rsmt_target_desc t;
        float worst = 0.0f;
        o.weights = formats[k];
        m = 0;
        if (k == 0)
            OK(rsmt_load_model_with_options(path, &o, &m));
        else
            OK(rsmt_load_model_from_memory_with_options(bytes, (size_t)len, &o, &m));
        memset(&mi, 0, sizeof mi);
        mi.struct_size = (uint32_t)sizeof mi;
        OK(rsmt_get_model_info(m, &mi));
        CHECK(mi.weights == formats[k] && mi.pose_floats == info.pose_floats);
        OK(rsmt_create_character(m, &d, &b));
        step(a, ref);
        step(b, out);
        ref[2] += 1.0f;
        t = target_desc(ref, 0.8f);
        OK(rsmt_set_target(a, &t));
        OK(rsmt_set_target(b, &t));
        for (int i = 0; i < 20; i++) {
            step(a, ref);
            step(b, out);
            CHECK(all_finite(out, N));
            float dd = max_diff(ref, out, N);
            if (dd > worst) worst = dd;
        }
        /* The tiny model's random weights amplify the rounding (0.02-0.03 here); the shipped
         * model's drift is held to 1 cm in tests/core/compact_weights.rs. */
        CHECK(worst > 0.0f && worst < 0.1f);
        OK(rsmt_destroy_character(a));
        OK(rsmt_destroy_character(b));
        OK(rsmt_destroy_model(m));
    }
    free(bytes);
    free(ref);
    free(out);
}

/* Batch jobs (ABI 1.6): 70 characters in the four conventions (every seventh holding, re-targets
 * mid-way) stepped and advanced through a job, its parts run last to first, against a twin crowd
 * through rsmt_step_batch / rsmt_advance_batch: the same bytes. Then the misuse errors. */
static void test_batch_jobs(void) {
    enum { K = 70 };
    static const float dts[] = {1.0f / 30.0f, 1.0f / 60.0f, 0.05f, 0.0f};
    rsmt_character serial[K], jobbed[K];
    float *cur = (float *)calloc(N, sizeof(float));
    float *a = (float *)calloc(K * (N + 1), sizeof(float));
    float *b = (float *)calloc(K * (N + 1), sizeof(float));
    uint32_t fa[K], fb[K], parts = 0, most = 0;
    rsmt_status sa[K], sb[K];
    rsmt_batch_job job = 0;
    int same = 1;
    OK(rsmt_create_batch_job(&job));
    CHECK(job != 0);
    for (int i = 0; i < K; i++) {
        uint32_t conv = (uint32_t)(i % 4);
        serial[i] = make((uint64_t)i + 500, conv);
        jobbed[i] = make((uint64_t)i + 500, conv);
    }
    for (int frame = 0; frame < 12; frame++) {
        float dt = dts[frame % 4];
        if (frame % 4 == 0) {
            for (int i = 0; i < K; i++) {
                float native[512], moved[512];
                uint32_t conv = (uint32_t)(i % 4);
                rsmt_target_desc t;
                if (i % 7 == 6 || (frame > 0 && i % 3 != frame % 3)) continue;
                OK(rsmt_get_pose(serial[i], cur, N));
                pose_from_engine(conv, cur, native);
                native[2] += 1.0f + 0.01f * (float)i;
                pose_to_engine(conv, native, moved);
                t = target_desc(moved, 0.5f + 0.02f * (float)(i % 20));
                OK(rsmt_set_target(serial[i], &t));
                OK(rsmt_set_target(jobbed[i], &t));
            }
        }
        memset(a, 0, K * (N + 1) * sizeof(float));
        memset(b, 0, K * (N + 1) * sizeof(float));
        if (frame % 2 == 0) {
            OK(rsmt_step_batch(serial, K, a, N + 1, fa, sa));
            OK(rsmt_prepare_step_job(job, jobbed, K, N + 1, &parts));
        } else {
            OK(rsmt_advance_batch(serial, K, dt, a, N + 1, fa, sa));
            OK(rsmt_prepare_advance_job(job, jobbed, K, dt, N + 1, &parts));
        }
        if (parts > most) most = parts;
        for (uint32_t p = parts; p-- > 0;) OK(rsmt_run_job_part(job, p));
        OK(rsmt_finish_job(job, b, fb, sb));
        same = same && memcmp(a, b, K * (N + 1) * sizeof(float)) == 0 &&
               memcmp(fa, fb, sizeof fa) == 0 && memcmp(sa, sb, sizeof sa) == 0;
    }
    printf("batch job vs batch calls, %d characters x 12 frames, up to %u parts: %s\n", K, most,
           same ? "the same bytes" : "DIFFERENT");
    CHECK(same && most >= 2);

    /* Misuse: each refused, nothing run or written. */
    FAILS(rsmt_run_job_part(job, 0), RSMT_STATUS_INVALID_ARGUMENT);     /* not prepared */
    FAILS(rsmt_finish_job(job, b, fb, sb), RSMT_STATUS_INVALID_ARGUMENT); /* not prepared */
    FAILS(rsmt_prepare_step_job(job, jobbed, K, N, NULL), RSMT_STATUS_NULL_ARGUMENT);
    FAILS(rsmt_prepare_advance_job(job, jobbed, K, NAN, N, &parts), RSMT_STATUS_NOT_FINITE);
    FAILS(rsmt_prepare_step_job(serial[0], jobbed, K, N, &parts), RSMT_STATUS_WRONG_HANDLE_KIND);
    OK(rsmt_prepare_step_job(job, jobbed, 3, N, &parts));
    CHECK(parts >= 1);
    FAILS(rsmt_prepare_step_job(job, jobbed, 3, N, &parts), RSMT_STATUS_INVALID_ARGUMENT);
    FAILS(rsmt_step(jobbed[0], cur, N, NULL), RSMT_STATUS_BUSY); /* held by the job */
    FAILS(rsmt_run_job_part(job, parts), RSMT_STATUS_INVALID_ARGUMENT);
    for (uint32_t p = 1; p < parts; p++) OK(rsmt_run_job_part(job, p));
    for (size_t i = 0; i < 3 * N; i++) b[i] = -9.0f;
    FAILS(rsmt_finish_job(job, b, fb, sb), RSMT_STATUS_INVALID_ARGUMENT); /* part 0 not run */
    CHECK(all_equal_to(b, 3 * N, -9.0f));
    OK(rsmt_run_job_part(job, 0));
    FAILS(rsmt_run_job_part(job, 0), RSMT_STATUS_INVALID_ARGUMENT); /* twice */
    FAILS(rsmt_finish_job(job, NULL, NULL, NULL), RSMT_STATUS_NULL_ARGUMENT);
    OK(rsmt_finish_job(job, b, NULL, NULL));
    CHECK(all_finite(b, 3 * N));
    OK(rsmt_step(jobbed[0], cur, N, NULL)); /* released */
    /* A prepared job destroyed releases its characters. */
    OK(rsmt_prepare_step_job(job, jobbed, 2, N, &parts));
    OK(rsmt_destroy_batch_job(job));
    FAILS(rsmt_run_job_part(job, 0), RSMT_STATUS_STALE_HANDLE);
    OK(rsmt_step(jobbed[1], cur, N, NULL));
    OK(rsmt_destroy_batch_job(0));

    for (int i = 0; i < K; i++) {
        OK(rsmt_destroy_character(serial[i]));
        OK(rsmt_destroy_character(jobbed[i]));
    }
    free(cur);
    free(a);
    free(b);
}

int main(int argc, char **argv) {
    const char *path = argc > 1 ? argv[1] : "tests/fixtures/tiny.rsmt";
    rsmt_status s = rsmt_load_model(path, &model);
    if (s != RSMT_STATUS_OK) {
        printf("cannot load %s: %s\n0 passed, 1 failed\n", path, last_error());
        return 1;
    }
    memset(&info, 0, sizeof info);
    info.struct_size = (uint32_t)sizeof info;
    OK(rsmt_get_model_info(model, &info));
    N = info.pose_floats;
    if (N > 512) {
        printf("the harness handles poses of at most 512 floats\n0 passed, 1 failed\n");
        return 1;
    }
    test_model_queries();
    test_lifecycle_and_arrival();
    test_styles();
    test_errors();
    test_batch();
    test_advance_batch();
    test_save_restore();
    test_conventions();
    test_retarget();
    test_compact_weights(path);
    test_api_1_4();
    test_api_1_5();
    test_batch_jobs();
    test_teardown(path);
    printf("%d passed, %d failed\n", passed, failed);
    return failed == 0 ? 0 : 1;
}
