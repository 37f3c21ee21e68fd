// The C++ wrapper (bindings/cpp/rsmt.hpp) on a bundle (argv[1], tests/fixtures/tiny.rsmt): load,
// model queries, characters, built-in and clip styles, targets, single, advance and batch steps
// (batch equal to single), retargeting to a user rig (rig poses map back onto the model
// character's, rig clips, errors), arrival on the planned frame, save/restore, move semantics (moved-from
// objects are null; destroying them does nothing), ABI 1.4 (pose, place, arrival residuals,
// prepare and prepare_batch, joint offsets, convert_pose), ABI 1.5 (advance and advance_batch
// of many), ABI 1.6 (rsmt::BatchJob on std::threads, bit for bit BatchStepper's), and every error surfacing as rsmt::Error with
// the library's status and message. Builds as C++17 and C++20, with exceptions (the default) or
// with -fno-exceptions -DRSMT_NO_EXCEPTIONS (errors come back in rsmt::Result). Prints
// "N passed, M failed"; exits 0 only when nothing failed.
#include "rsmt.hpp"
#include "pool.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <optional>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

namespace {

int passed = 0;
int failed = 0;

void check(bool ok, const char *what, int line) {
    if (ok) {
        passed++;
    } else {
        failed++;
        std::printf("FAILED line %d: %s\n    (last error: %s)\n", line, what,
                    rsmt::last_error().c_str());
    }
}

#define CHECK(c) check(static_cast<bool>(c), #c, __LINE__)

// V(expr): the value of a call that must succeed (in no-exceptions mode, unwrapped from its
// Result; a failure there is reported and ends the program, as an exception would).
#if defined(RSMT_NO_EXCEPTIONS)
template <class T>
T unwrap(rsmt::Result<T> &&r, int line) {
    if (!r) {
        std::printf("FAILED line %d: unexpected error %u: %s\n%d passed, %d failed\n", line,
                    static_cast<unsigned>(r.status()), r.error().message().c_str(), passed,
                    failed + 1);
        std::exit(1);
    }
    return std::move(r).value();
}
inline void unwrap(rsmt::Result<void> &&r, int line) {
    if (!r) {
        std::printf("FAILED line %d: unexpected error %u: %s\n%d passed, %d failed\n", line,
                    static_cast<unsigned>(r.status()), r.error().message().c_str(), passed,
                    failed + 1);
        std::exit(1);
    }
}
#define V(expr) unwrap((expr), __LINE__)
#else
#define V(expr) (expr)
#endif

// The error's message is the library's (or, for the wrapper's own checks, "rsmt.hpp: ...").
void check_message(const rsmt::Error &e, const char *what, int line, bool library) {
    if (library) {
        const std::string lib = rsmt::last_error();
        const bool ok = !e.message().empty() && e.message() == lib && lib == e.what();
        check(ok, what, line);
        if (!ok)
            std::printf("    message '%s' vs rsmt_last_error '%s'\n", e.message().c_str(),
                        lib.c_str());
    } else {
        check(e.message().rfind("rsmt.hpp: ", 0) == 0, what, line);
    }
}

// Checks that `expr` fails with `want`, that the error carries the library's message (the
// thread's rsmt_last_error right after the failure, non-empty) and, in exception mode, that it
// is thrown as rsmt::Error (and nothing else).
#if defined(RSMT_NO_EXCEPTIONS)
#define EXPECT_ERROR(expr, want) expect_error_result((expr), (want), #expr, __LINE__, true)
#define EXPECT_WRAPPER_ERROR(expr, want) expect_error_result((expr), (want), #expr, __LINE__, false)
template <class R>
void expect_error_result(R &&r, rsmt::Status want, const char *what, int line, bool library) {
    const bool ok = !r && r.status() == want;
    check(ok, what, line);
    if (!ok) {
        std::printf("    wanted status %u, got %u\n", static_cast<unsigned>(want),
                    static_cast<unsigned>(r.status()));
        return;
    }
    check_message(r.error(), what, line, library);
}
#else
#define EXPECT_ERROR(expr, want) EXPECT_ERROR_IMPL(expr, want, true)
#define EXPECT_WRAPPER_ERROR(expr, want) EXPECT_ERROR_IMPL(expr, want, false)
#define EXPECT_ERROR_IMPL(expr, want, library)                                                 \
    do {                                                                                       \
        bool thrown = false;                                                                   \
        try {                                                                                  \
            (void)(expr);                                                                      \
        } catch (const rsmt::Error &e) {                                                       \
            thrown = true;                                                                     \
            const bool same = e.status() == (want);                                            \
            check(same, #expr " status", __LINE__);                                            \
            if (!same)                                                                         \
                std::printf("    wanted status %u, got %u: %s\n",                              \
                            static_cast<unsigned>(want), static_cast<unsigned>(e.status()),    \
                            e.what());                                                         \
            check_message(e, #expr, __LINE__, library);                                        \
        } catch (...) {                                                                        \
            thrown = true;                                                                     \
            check(false, #expr " threw something other than rsmt::Error", __LINE__);           \
        }                                                                                      \
        if (!thrown) check(false, #expr " did not throw", __LINE__);                           \
    } while (0)
#endif

rsmt::ModelInfo info;
size_t N = 0;

float max_diff(const float *a, const float *b, size_t n) {
    float m = 0.0f;
    for (size_t i = 0; i < n; i++) {
        const float d = std::fabs(a[i] - b[i]);
        if (!(d <= m)) m = std::isnan(d) ? INFINITY : d;
    }
    return m;
}

bool all_finite(rsmt::Span<const float> p) {
    for (float v : p)
        if (!std::isfinite(v)) return false;
    return true;
}

rsmt::Character make(const rsmt::Model &model, uint64_t seed,
                     uint32_t convention = RSMT_CONVENTION_NATIVE) {
    return V(model.create_character(seed, convention));
}

// The current pose of a holding character (a holding step).
std::vector<float> current(rsmt::Character &c) {
    std::vector<float> p = c.make_pose();
    CHECK(V(c.step(p)) == RSMT_FLAG_HOLDING);
    return p;
}

// Records `frames` poses of a transition (for style clips and histories).
std::vector<float> record(const rsmt::Model &model, uint64_t seed, uint32_t frames) {
    rsmt::Character c = make(model, seed);
    std::vector<float> target = current(c);
    target[0] += 0.5f;
    target[2] += 2.0f;
    rsmt::Target t;
    t.pose = target;
    t.seconds = 2.5f;
    V(c.set_target(t));
    std::vector<float> clip(frames * N);
    for (uint32_t k = 0; k < frames; k++)
        V(c.step(rsmt::Span<float>(clip.data() + k * N, N)));
    return clip;
}

void test_library() {
    CHECK(rsmt::abi_version() == RSMT_ABI_VERSION);
    CHECK(rsmt::abi_compatible());
    CHECK(std::strlen(rsmt::version_string()) > 0);
    CHECK(std::string(rsmt::status_string(RSMT_STATUS_PARTIAL)) ==
          "some items of a batched call failed");
    // The handle classes are move-only.
    CHECK(!std::is_copy_constructible<rsmt::Model>::value);
    CHECK(!std::is_copy_assignable<rsmt::Character>::value);
    CHECK(!std::is_copy_constructible<rsmt::Style>::value);
    CHECK(std::is_nothrow_move_constructible<rsmt::Character>::value);
    CHECK(std::is_nothrow_move_assignable<rsmt::Model>::value);
}

void test_model_queries(const rsmt::Model &model) {
    CHECK(info.joint_count > 0 && info.pose_floats == 10 + 4 * info.joint_count);
    CHECK(info.fps > 0.0f && info.min_duration_frames <= info.max_duration_frames);
    CHECK(V(model.style_name(0)) == "neutral");
    CHECK(V(model.start_name(0)) == "walk");
    CHECK(!V(model.joint_name(0)).empty());
    CHECK(!V(model.name()).empty());
    CHECK(!V(model.licence()).empty());
    const std::vector<int32_t> parents = V(model.joint_parents());
    CHECK(parents.size() == info.joint_count && parents[0] == -1);
    const rsmt::ModelInfo again = V(model.info());
    CHECK(again.pose_floats == info.pose_floats && again.fps == info.fps);
}

// A character brought to a target arrives exactly on the planned frame, then holds.
void test_arrival(const rsmt::Model &model) {
    rsmt::Style neutral = V(model.builtin_style("neutral"));
    CHECK(neutral && neutral.id() != 0);
    rsmt_character_desc d = rsmt::character_desc_default();
    CHECK(d.struct_size == sizeof d && d.noise_scale == 1.0f && d.style == 0);
    d.seed = 7;
    d.start_name = "walk";
    d.style = neutral.id();
    rsmt::Character c = V(model.create_character(d));
    CHECK(c && c.pose_floats() == N);
    neutral.reset(); // the character keeps its own reference
    CHECK(!neutral);

    std::vector<float> cur = current(c);
    CHECK(all_finite(cur));
    std::vector<float> target = cur;
    target[2] += 1.2f; // 1.2 m forward (native +Z)
    rsmt::Target t;
    t.pose = target;
    t.seconds = 1.1f;
    t.use_root_velocity = true;
    t.root_velocity = {{0.0f, 0.0f, 1.0f}};
    V(c.set_target(t));
    const uint32_t planned = static_cast<uint32_t>(std::floor(t.seconds * info.fps + 0.5f));
    CHECK(V(c.frames_left()) == planned);
    std::vector<float> out = c.make_pose();
    uint32_t arrived_at = 0;
    for (uint32_t k = 0; k < planned; k++) {
        const uint32_t flags = V(c.step(out));
        if (k + 1 < planned)
            CHECK(flags == RSMT_FLAG_IN_TRANSITION);
        else
            CHECK(flags == RSMT_FLAG_ARRIVED);
        if (flags & RSMT_FLAG_ARRIVED) arrived_at = k + 1;
        CHECK(all_finite(out));
    }
    std::printf("arrived after %u frames (planned %u)\n", arrived_at, planned);
    CHECK(arrived_at == planned);
    CHECK(V(c.frames_left()) == 0);
    const rsmt::RootMotion m = V(c.root_motion());
    CHECK(all_finite(m.position) && all_finite(m.rotation));
    const std::vector<float> reached = out;
    CHECK(V(c.step(out)) == RSMT_FLAG_HOLDING);
    CHECK(max_diff(out.data(), reached.data(), N) == 0.0f);

    // Clamped duration, then advance at 90 Hz, then an engine-driven frame.
    t = rsmt::Target();
    t.pose = reached;
    t.seconds = 0.01f;
    V(c.set_target(t));
    CHECK(V(c.step(out)) == (RSMT_FLAG_IN_TRANSITION | RSMT_FLAG_CLAMPED));
    for (int k = 0; k < 9; k++) V(c.advance(1.0f / 90.0f, out));
    CHECK(all_finite(out));
    V(c.push_frame(reached));
    CHECK(V(c.step(out)) == RSMT_FLAG_HOLDING && max_diff(out.data(), reached.data(), N) == 0.0f);

    // A raw descriptor works too.
    rsmt_target_desc raw = rsmt::target_desc_default();
    raw.target = target.data();
    raw.pose_floats = static_cast<uint32_t>(N);
    raw.seconds = 0.5f;
    V(c.set_target(raw));
    CHECK(V(c.step(out)) == RSMT_FLAG_IN_TRANSITION);
}

void test_styles(const rsmt::Model &model) {
    const std::vector<float> clip = record(model, 3, 40);
    rsmt::Clip view;
    view.poses = clip;
    view.pose_floats = static_cast<uint32_t>(N);
    view.fps = info.fps;
    rsmt::Style s = V(model.create_style(view));
    CHECK(s);
    rsmt::Character c = make(model, 1);
    V(c.set_style(s));
    s = rsmt::Style(); // destroys the handle; the character keeps the style
    CHECK(!s);
    view.fps = 2.0f * info.fps; // resampled to half the frames
    V(c.set_style_clip(view));
    std::vector<float> out = c.make_pose();
    V(c.step(out));
    rsmt::Style b = V(model.builtin_style(std::string("neutral")));
    V(c.set_style(b));
    V(b.destroy());
    CHECK(!b);
    V(b.destroy()); // null: nothing to do
}

// Moved-from objects are null, and destroying them is a no-op; moving into a live object
// destroys what it held.
void test_move_semantics(const char *path) {
    rsmt::Model m1 = V(rsmt::Model::load(path));
    const rsmt_model id = m1.id();
    rsmt::Model m2(std::move(m1));
    CHECK(!m1 && m1.id() == 0 && m2.id() == id);
    V(m1.destroy()); // a no-op
    m1.reset();      // a no-op
    CHECK(V(m2.info()).pose_floats == N);

    rsmt::Character a = make(m2, 11);
    const rsmt_character aid = a.id();
    rsmt::Character b = std::move(a);
    CHECK(!a && a.id() == 0 && a.pose_floats() == 0 && b.id() == aid && b.pose_floats() == N);
    V(a.destroy());
    a.reset();
    std::vector<float> out = b.make_pose();
    CHECK(V(b.step(out)) == RSMT_FLAG_HOLDING);
    // Move-assign over a live character: the old one is destroyed.
    rsmt::Character other = make(m2, 12);
    const rsmt_character old = other.id();
    other = std::move(b);
    CHECK(!b && other.id() == aid);
    CHECK(rsmt_step(old, out.data(), N, nullptr) == RSMT_STATUS_STALE_HANDLE);
    // Self-move leaves it intact.
    rsmt::Character &alias = other;
    other = std::move(alias);
    CHECK(other.id() == aid);

    rsmt::Style s1 = V(m2.builtin_style("neutral"));
    rsmt::Style s2;
    s2 = std::move(s1);
    CHECK(!s1 && s2);
    V(s1.destroy());

    // A moved-from object used in a call gets the library's null-handle error.
    EXPECT_ERROR(a.step(out), RSMT_STATUS_NULL_HANDLE);
    EXPECT_ERROR(m1.info(), RSMT_STATUS_NULL_HANDLE);

    // release / adopt round trip.
    const rsmt_character raw = other.release();
    CHECK(!other);
    rsmt::Character back = rsmt::Character::adopt(raw, static_cast<uint32_t>(N));
    CHECK(V(back.step(out)) == RSMT_FLAG_HOLDING);

    // Destroying the model under a live character: the character keeps running.
    m2 = rsmt::Model();
    CHECK(!m2);
    CHECK(V(back.step(out)) == RSMT_FLAG_HOLDING);

    // Scope exit destroys everything; the moved-from objects' destructors do nothing.
    {
        rsmt::Character scoped = make(V(rsmt::Model::load(path)), 13);
        CHECK(scoped);
        rsmt::Character keep = std::move(scoped);
        CHECK(keep && !scoped);
    }
}

void test_batch(const rsmt::Model &model) {
    const int K = 5;
    std::vector<rsmt::Character> single, batch;
    for (int i = 0; i < K; i++) {
        single.push_back(make(model, static_cast<uint64_t>(i)));
        batch.push_back(make(model, static_cast<uint64_t>(i)));
        std::vector<float> cur = current(single[i]);
        current(batch[i]);
        if (i == K - 1) continue; // holds
        cur[0] += 0.3f * static_cast<float>(i);
        cur[2] += 1.5f;
        rsmt::Target t;
        t.pose = cur;
        t.seconds = 0.5f + 0.25f * static_cast<float>(i);
        V(single[i].set_target(t));
        V(batch[i].set_target(t));
    }
    rsmt::BatchStepper stepper;
    std::vector<float> one(N);
    float worst = 0.0f;
    bool all_arrived = true;
    // Long enough for every transition to arrive (durations are clamped to the model's range).
    const int frames = static_cast<int>(info.max_duration_frames) + 2;
    for (int frame = 0; frame < frames; frame++) {
        V(stepper.step(batch));
        CHECK(stepper.size() == static_cast<size_t>(K) && stepper.stride() == N);
        for (int i = 0; i < K; i++) {
            const uint32_t f = V(single[i].step(one));
            CHECK(f == stepper.flags(i) && stepper.status(i) == RSMT_STATUS_OK);
            CHECK(stepper.pose(i).size() == N);
            const float d = max_diff(one.data(), stepper.pose(i).data(), N);
            if (d > worst) worst = d;
            if (frame == frames - 1) all_arrived = all_arrived && (f & RSMT_FLAG_HOLDING) != 0;
        }
    }
    std::printf("batch vs single, %d characters x %d frames: max |difference| %.3g\n", K,
                frames, static_cast<double>(worst));
    CHECK(worst <= 1e-5f);
    CHECK(all_arrived);

    // One-shot into caller buffers.
    std::vector<float> poses(K * (N + 1), -9.0f);
    std::vector<uint32_t> flags(K, 77u);
    std::vector<rsmt_status> status(K, RSMT_STATUS_PANIC);
    V(rsmt::step_batch(batch, poses, N + 1, flags, status));
    CHECK(flags[0] == RSMT_FLAG_HOLDING && status[K - 1] == RSMT_STATUS_OK);
    CHECK(poses[N] == -9.0f && all_finite(rsmt::Span<const float>(poses.data(), N)));
    V(rsmt::step_batch(batch, poses, N + 1));
    std::vector<rsmt::Character> none;
    V(stepper.step(none));
    CHECK(stepper.size() == 0);

    // A failed character fails alone: PARTIAL, with its status readable afterwards.
    std::vector<rsmt::Character> mixed;
    mixed.push_back(make(model, 40));
    mixed.push_back(make(model, 41));
    mixed.push_back(make(model, 42));
    CHECK(rsmt_destroy_character(mixed[1].id()) == RSMT_STATUS_OK); // stale behind its back
    EXPECT_ERROR(stepper.step(mixed), RSMT_STATUS_PARTIAL);
    CHECK(stepper.status(0) == RSMT_STATUS_OK && stepper.status(1) == RSMT_STATUS_STALE_HANDLE &&
          stepper.status(2) == RSMT_STATUS_OK);
    CHECK(stepper.flags(0) == RSMT_FLAG_HOLDING && stepper.flags(1) == 0);
    mixed.erase(mixed.begin(), mixed.begin() + 1);
    mixed.erase(mixed.begin() + 1);
    EXPECT_ERROR(stepper.step(mixed), RSMT_STATUS_STALE_HANDLE); // none stepped
    // The wrapper's own buffer checks.
    EXPECT_WRAPPER_ERROR(rsmt::step_batch(batch, rsmt::Span<float>(poses.data(), N), N),
                         RSMT_STATUS_WRONG_SIZE);
    EXPECT_WRAPPER_ERROR(
        rsmt::step_batch(batch, poses, N, rsmt::Span<uint32_t>(flags.data(), 1)),
        RSMT_STATUS_WRONG_SIZE);
    EXPECT_ERROR(rsmt::step_batch(batch, poses, N - 1), RSMT_STATUS_WRONG_SIZE);
}

// ABI 1.5: BatchStepper::advance and advance_batch (rsmt_advance_batch) against
// Character::advance one by one, on an uneven engine clock.
void test_advance_batch(const rsmt::Model &model) {
    const int K = 3;
    const float dts[] = {1.0f / 60, 0.1f, 0.0f, 1.0f / 144, 0.05f};
    std::vector<rsmt::Character> single, batch;
    for (int i = 0; i < K; i++) {
        single.push_back(make(model, static_cast<uint64_t>(i) + 50, RSMT_CONVENTION_GODOT));
        batch.push_back(make(model, static_cast<uint64_t>(i) + 50, RSMT_CONVENTION_GODOT));
        if (i == K - 1) continue; // holds
        std::vector<float> cur = V(single[i].pose());
        cur[2] += 1.0f + 0.5f * static_cast<float>(i);
        rsmt::Target t;
        t.pose = cur;
        t.seconds = 0.6f + 0.3f * static_cast<float>(i);
        V(single[i].set_target(t));
        V(batch[i].set_target(t));
    }
    rsmt::BatchStepper stepper;
    std::vector<float> one(N);
    float worst = 0.0f;
    int arrived = 0;
    for (int frame = 0; frame < 60; frame++) {
        const float dt = dts[frame % 5];
        V(stepper.advance(batch, dt));
        for (int i = 0; i < K; i++) {
            const uint32_t f = V(single[i].advance(dt, one));
            CHECK(f == stepper.flags(i) && stepper.status(i) == RSMT_STATUS_OK);
            const float d = max_diff(one.data(), stepper.pose(i).data(), N);
            if (d > worst) worst = d;
            if (f & RSMT_FLAG_ARRIVED) arrived++;
        }
    }
    std::printf("advance batch vs advance, %d characters x 60 engine frames: max |difference| %.3g\n",
                K, static_cast<double>(worst));
    CHECK(worst <= 1e-5f);
    CHECK(arrived == K - 1);
    // One-shot into caller buffers: the stepper's bits for the same call on twins.
    std::vector<rsmt::Character> a, b;
    for (int i = 0; i < K; i++) {
        a.push_back(make(model, static_cast<uint64_t>(i) + 60));
        b.push_back(make(model, static_cast<uint64_t>(i) + 60));
        std::vector<float> cur = V(a[i].pose());
        cur[2] += 1.0f;
        rsmt::Target t;
        t.pose = cur;
        V(a[i].set_target(t));
        V(b[i].set_target(t));
    }
    std::vector<float> poses(K * (N + 1), -9.0f);
    std::vector<uint32_t> flags(K, 77u);
    for (int k = 0; k < 3; k++) {
        V(rsmt::advance_batch(a, 0.05f, poses, N + 1, flags));
        V(stepper.advance(b, 0.05f));
    }
    for (int i = 0; i < K; i++) {
        CHECK(max_diff(poses.data() + i * (N + 1), stepper.pose(i).data(), N) == 0.0f);
        CHECK(flags[i] == stepper.flags(i) && (flags[i] & RSMT_FLAG_IN_TRANSITION) != 0);
    }
    CHECK(poses[N] == -9.0f);
    EXPECT_ERROR(stepper.advance(batch, NAN), RSMT_STATUS_NOT_FINITE);
    EXPECT_ERROR(rsmt::advance_batch(batch, -1.0f, poses, N + 1), RSMT_STATUS_INVALID_ARGUMENT);
    EXPECT_WRAPPER_ERROR(rsmt::advance_batch(batch, 0.1f, rsmt::Span<float>(poses.data(), N), N),
                         RSMT_STATUS_WRONG_SIZE);
}

void test_save_restore(const rsmt::Model &model) {
    rsmt::Character a = make(model, 21), b = make(model, 22);
    std::vector<float> cur = current(a);
    cur[2] += 1.5f;
    rsmt::Target t;
    t.pose = cur;
    V(a.set_target(t));
    std::vector<float> out(N), again(N);
    for (int k = 0; k < 8; k++) V(a.step(out));
    const std::vector<uint8_t> blob = V(a.save_state());
    CHECK(!blob.empty());
    std::vector<float> rest(30 * N);
    for (int k = 0; k < 30; k++) V(a.step(rsmt::Span<float>(rest.data() + k * N, N)));
    V(b.restore_state(blob));
    float worst = 0.0f;
    for (int k = 0; k < 30; k++) {
        V(b.step(again));
        const float d = max_diff(again.data(), rest.data() + k * N, N);
        if (d > worst) worst = d;
    }
    CHECK(worst == 0.0f);
}

// Every error path of the wrapper, each through the library: the status and the library's
// message come back as rsmt::Error (or in the Result).
void test_errors(const rsmt::Model &model, const char *path) {
    // Loading.
    EXPECT_ERROR(rsmt::Model::load("/no/such/file.rsmt"), RSMT_STATUS_IO);
    EXPECT_ERROR(rsmt::Model::load(std::string("/no/such/file.rsmt")), RSMT_STATUS_IO);
    const std::vector<uint8_t> junk(64, 0x5A);
    EXPECT_ERROR(rsmt::Model::load_from_memory(junk), RSMT_STATUS_BUNDLE_FORMAT);
    EXPECT_ERROR(rsmt::Model::load_from_memory(rsmt::Span<const uint8_t>()),
                 RSMT_STATUS_NULL_ARGUMENT);
    {
        std::FILE *f = std::fopen(path, "rb");
        CHECK(f != nullptr);
        std::vector<uint8_t> bytes;
        if (f) {
            unsigned char buf[65536];
            size_t got;
            while ((got = std::fread(buf, 1, sizeof buf, f)) > 0) bytes.insert(bytes.end(), buf, buf + got);
            std::fclose(f);
        }
        rsmt::Model from_memory = V(rsmt::Model::load_from_memory(bytes));
        CHECK(V(from_memory.info()).pose_floats == N);
        CHECK(V(from_memory.info()).weights == RSMT_WEIGHTS_F32);
        rsmt::Model half = V(rsmt::Model::load_from_memory(bytes, RSMT_WEIGHTS_BF16));
        CHECK(V(half.info()).weights == RSMT_WEIGHTS_BF16);
        EXPECT_ERROR(rsmt::Model::load(path, 7u), RSMT_STATUS_INVALID_ARGUMENT);
        bytes.resize(bytes.size() / 2);
        EXPECT_ERROR(rsmt::Model::load_from_memory(bytes), RSMT_STATUS_BUNDLE_FORMAT);
    }

    // Model queries.
    EXPECT_ERROR(model.joint_name(100000), RSMT_STATUS_INVALID_ARGUMENT);
    EXPECT_ERROR(model.style_name(100000), RSMT_STATUS_INVALID_ARGUMENT);
    EXPECT_ERROR(model.start_name(100000), RSMT_STATUS_INVALID_ARGUMENT);

    // Styles.
    EXPECT_ERROR(model.builtin_style("no-such-style"), RSMT_STATUS_INVALID_ARGUMENT);
    {
        const std::string msg = rsmt::last_error();
        CHECK(msg.find("no-such-style") != std::string::npos &&
              msg.find("neutral") != std::string::npos);
    }
    EXPECT_ERROR(model.builtin_style(nullptr), RSMT_STATUS_NULL_ARGUMENT);
    const std::vector<float> clip = record(model, 8, 20);
    rsmt::Clip view;
    view.poses = clip;
    view.pose_floats = static_cast<uint32_t>(N);
    view.fps = info.fps;
    rsmt::Clip bad = view;
    bad.poses = rsmt::Span<const float>(clip.data(), 3 * N);
    EXPECT_ERROR(model.create_style(bad), RSMT_STATUS_INVALID_ARGUMENT); // too few frames
    bad = view;
    bad.fps = -30.0f;
    EXPECT_ERROR(model.create_style(bad), RSMT_STATUS_INVALID_ARGUMENT);
    bad.fps = INFINITY;
    EXPECT_ERROR(model.create_style(bad), RSMT_STATUS_NOT_FINITE);
    bad = view;
    bad.convention = 7;
    EXPECT_ERROR(model.create_style(bad), RSMT_STATUS_INVALID_ARGUMENT);
    bad = view;
    bad.pose_floats = static_cast<uint32_t>(N + 4);
    bad.poses = rsmt::Span<const float>(clip.data(), 10 * (N + 4));
    EXPECT_ERROR(model.create_style(bad), RSMT_STATUS_WRONG_SIZE);
    bad = view;
    bad.poses = rsmt::Span<const float>();
    EXPECT_ERROR(model.create_style(bad), RSMT_STATUS_INVALID_ARGUMENT); // 0 frames
    bad = view;
    bad.poses = rsmt::Span<const float>(clip.data(), clip.size() - 1);
    EXPECT_WRAPPER_ERROR(model.create_style(bad), RSMT_STATUS_WRONG_SIZE);
    std::vector<float> nan_clip = clip;
    nan_clip[N + 5] = NAN;
    bad = view;
    bad.poses = nan_clip;
    EXPECT_ERROR(model.create_style(bad), RSMT_STATUS_NOT_FINITE);

    // Creation.
    rsmt_character_desc d = rsmt::character_desc_default();
    d.start_name = "jump";
    EXPECT_ERROR(model.create_character(d), RSMT_STATUS_INVALID_ARGUMENT);
    d = rsmt::character_desc_default();
    d.convention = 4;
    EXPECT_ERROR(model.create_character(d), RSMT_STATUS_INVALID_ARGUMENT);
    EXPECT_ERROR(model.create_character(1, 0x7FFFFFFFu), RSMT_STATUS_INVALID_ARGUMENT);
    d = rsmt::character_desc_default();
    d.noise_scale = NAN;
    EXPECT_ERROR(model.create_character(d), RSMT_STATUS_NOT_FINITE);
    d.noise_scale = -0.5f;
    EXPECT_ERROR(model.create_character(d), RSMT_STATUS_INVALID_ARGUMENT);
    d = rsmt::character_desc_default();
    d.history = clip.data();
    d.history_frames = 9;
    d.pose_floats = static_cast<uint32_t>(N);
    EXPECT_ERROR(model.create_character(d), RSMT_STATUS_WRONG_SIZE);
    d = rsmt::character_desc_default();
    d.struct_size = 12;
    EXPECT_ERROR(model.create_character(d), RSMT_STATUS_WRONG_SIZE);
    {
        rsmt::Style dead = V(model.builtin_style("neutral"));
        d = rsmt::character_desc_default();
        d.style = dead.id();
        V(dead.destroy());
        EXPECT_ERROR(model.create_character(d), RSMT_STATUS_STALE_HANDLE);
        V(dead.destroy()); // null now: nothing to do
    }

    // A character and its twin that never sees the errors: afterwards both move identically.
    rsmt::Character a = make(model, 5, RSMT_CONVENTION_UNITY);
    rsmt::Character twin = make(model, 5, RSMT_CONVENTION_UNITY);
    std::vector<float> cur = current(a);
    current(twin);
    cur[2] += 1.0f;
    const std::vector<uint8_t> before = V(a.save_state());

    rsmt::Target good;
    good.pose = cur;
    rsmt::Target t = good;
    t.pose = rsmt::Span<const float>(cur.data(), N - 4);
    EXPECT_ERROR(a.set_target(t), RSMT_STATUS_WRONG_SIZE);
    t = good;
    t.pose = rsmt::Span<const float>();
    EXPECT_ERROR(a.set_target(t), RSMT_STATUS_NULL_ARGUMENT);
    std::vector<float> nan_pose = cur;
    nan_pose[11] = NAN;
    t = good;
    t.pose = nan_pose;
    EXPECT_ERROR(a.set_target(t), RSMT_STATUS_NOT_FINITE);
    t = good;
    t.prev = nan_pose;
    EXPECT_ERROR(a.set_target(t), RSMT_STATUS_NOT_FINITE);
    t = good;
    t.prev = rsmt::Span<const float>(cur.data(), 4);
    EXPECT_WRAPPER_ERROR(a.set_target(t), RSMT_STATUS_WRONG_SIZE);
    t = good;
    t.seconds = 0.0f;
    EXPECT_ERROR(a.set_target(t), RSMT_STATUS_INVALID_ARGUMENT);
    t.seconds = -2.0f;
    EXPECT_ERROR(a.set_target(t), RSMT_STATUS_INVALID_ARGUMENT);
    t.seconds = NAN;
    EXPECT_ERROR(a.set_target(t), RSMT_STATUS_NOT_FINITE);
    t = good;
    t.use_root_velocity = true;
    t.prev = cur;
    EXPECT_ERROR(a.set_target(t), RSMT_STATUS_INVALID_ARGUMENT);
    t = good;
    t.use_root_velocity = true;
    t.root_velocity[0] = INFINITY;
    EXPECT_ERROR(a.set_target(t), RSMT_STATUS_NOT_FINITE);
    rsmt_target_desc raw = rsmt::target_desc_default();
    raw.target = cur.data();
    raw.pose_floats = static_cast<uint32_t>(N);
    raw.flags = 0x10;
    EXPECT_ERROR(a.set_target(raw), RSMT_STATUS_INVALID_ARGUMENT);
    raw.flags = 0;
    raw.struct_size = 0;
    EXPECT_ERROR(a.set_target(raw), RSMT_STATUS_WRONG_SIZE);

    const size_t P = 2u * info.phase_channels;
    std::vector<float> phase(P + 1, 0.25f);
    EXPECT_ERROR(a.set_phase(rsmt::Span<const float>(phase.data(), P + 1)),
                 RSMT_STATUS_WRONG_SIZE);
    EXPECT_ERROR(a.set_phase(rsmt::Span<const float>()), RSMT_STATUS_NULL_ARGUMENT);
    phase[0] = NAN;
    EXPECT_ERROR(a.set_phase(rsmt::Span<const float>(phase.data(), P)), RSMT_STATUS_NOT_FINITE);
    phase[0] = 0.25f;
    EXPECT_ERROR(a.push_frame(rsmt::Span<const float>(cur.data(), N - 1)), RSMT_STATUS_WRONG_SIZE);
    EXPECT_ERROR(a.push_frame(nan_pose), RSMT_STATUS_NOT_FINITE);
    EXPECT_ERROR(a.push_frame(rsmt::Span<const float>()), RSMT_STATUS_NULL_ARGUMENT);

    std::vector<float> out(N + 1, -3.0f);
    EXPECT_ERROR(a.step(out), RSMT_STATUS_WRONG_SIZE);
    EXPECT_ERROR(a.step(rsmt::Span<float>()), RSMT_STATUS_NULL_ARGUMENT);
    EXPECT_ERROR(a.advance(NAN, rsmt::Span<float>(out.data(), N)), RSMT_STATUS_NOT_FINITE);
    EXPECT_ERROR(a.advance(-1.0f, rsmt::Span<float>(out.data(), N)),
                 RSMT_STATUS_INVALID_ARGUMENT);
    EXPECT_ERROR(a.advance(0.1f, rsmt::Span<float>(out.data(), N - 1)), RSMT_STATUS_WRONG_SIZE);
    bool untouched = true;
    for (float v : out) untouched = untouched && v == -3.0f;
    CHECK(untouched);

    rsmt::Style empty_style;
    EXPECT_ERROR(a.set_style(empty_style), RSMT_STATUS_NULL_HANDLE);
    {
        rsmt::Style gone = V(model.builtin_style("neutral"));
        const rsmt_style raw_gone = gone.id();
        V(gone.destroy());
        rsmt::Style stale = rsmt::Style::adopt(raw_gone);
        EXPECT_ERROR(a.set_style(stale), RSMT_STATUS_STALE_HANDLE);
        EXPECT_ERROR(stale.destroy(), RSMT_STATUS_STALE_HANDLE);
        CHECK(!stale);
        rsmt::Style wrong = rsmt::Style::adopt(model.id()); // a model handle posing as a style
        EXPECT_ERROR(a.set_style(wrong), RSMT_STATUS_WRONG_HANDLE_KIND);
        (void)wrong.release();
    }
    bad = view;
    bad.fps = -1.0f;
    EXPECT_ERROR(a.set_style_clip(bad), RSMT_STATUS_INVALID_ARGUMENT);
    bad.poses = rsmt::Span<const float>(clip.data(), clip.size() - 2);
    EXPECT_WRAPPER_ERROR(a.set_style_clip(bad), RSMT_STATUS_WRONG_SIZE);

    std::vector<uint8_t> broken = before;
    EXPECT_ERROR(a.restore_state(rsmt::Span<const uint8_t>(broken.data(), broken.size() - 1)),
                 RSMT_STATUS_INVALID_ARGUMENT);
    EXPECT_ERROR(a.restore_state(rsmt::Span<const uint8_t>()), RSMT_STATUS_NULL_ARGUMENT);
    broken[broken.size() / 2] ^= 0x01;
    EXPECT_ERROR(a.restore_state(broken), RSMT_STATUS_INVALID_ARGUMENT);
    broken = before;
    broken[4] = 99;
    EXPECT_ERROR(a.restore_state(broken), RSMT_STATUS_VERSION_MISMATCH);

    // Nothing changed.
    CHECK(V(a.save_state()) == before);
    V(a.set_target(good));
    V(twin.set_target(good));
    std::vector<float> pa(N), pb(N);
    float worst = 0.0f;
    bool same_flags = true;
    for (int k = 0; k < 35; k++) {
        const uint32_t fa = V(a.step(pa));
        const uint32_t fb = V(twin.step(pb));
        same_flags = same_flags && fa == fb;
        const float dd = max_diff(pa.data(), pb.data(), N);
        if (dd > worst) worst = dd;
    }
    CHECK(same_flags && worst == 0.0f);

    // Stale handles after destroying behind the wrapper's back.
    rsmt::Character victim = make(model, 6);
    CHECK(rsmt_destroy_character(victim.id()) == RSMT_STATUS_OK);
    EXPECT_ERROR(victim.step(pa), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(victim.set_target(good), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(victim.push_frame(cur), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(victim.set_phase(rsmt::Span<const float>(phase.data(), P)),
                 RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(victim.frames_left(), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(victim.root_motion(), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(victim.save_state(), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(victim.restore_state(before), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(victim.advance(0.1f, pa), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(victim.set_style_clip(view), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(victim.destroy(), RSMT_STATUS_STALE_HANDLE);
    CHECK(!victim);
}

// rsmt::destroy_all(): every wrapper object's handle goes stale; the destructors stay harmless.
void test_destroy_all(const char *path) {
    rsmt::Model m = V(rsmt::Model::load(path));
    rsmt::Style s = V(m.builtin_style("neutral"));
    rsmt::Character c = make(m, 3);
    std::vector<float> out = c.make_pose();
    V(c.step(out));
    V(rsmt::destroy_all());
    EXPECT_ERROR(c.step(out), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(m.info(), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(m.create_character(), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(s.destroy(), RSMT_STATUS_STALE_HANDLE);
    CHECK(c && m && !s);
    // c and m are destroyed at scope exit: stale, ignored.
}

// A rig of the model's joints under a "root" bone, every bone +Y-pointing in turned rest frames,
// plus a finger the model lacks, in the Unreal convention.
rsmt::Rig test_rig(const rsmt::Model &model) {
    rsmt::Rig rig;
    rig.convention = RSMT_CONVENTION_UNREAL;
    const std::vector<int32_t> parents = V(model.joint_parents());
    rsmt::RigBone root;
    root.name = "root";
    rig.bones.push_back(root);
    for (size_t j = 0; j < parents.size(); j++) {
        rsmt::RigBone b;
        b.name = V(model.joint_name(static_cast<uint32_t>(j)));
        b.parent = parents[j] + 1;
        const float a = 0.3f + 0.1f * static_cast<float>(j);
        b.rest_rotation = {{0.0f, std::sin(a / 2), 0.0f, std::cos(a / 2)}};
        b.rest_offset = {{0.0f, 0.0f, j == 0 ? 100.0f : 10.0f}}; // Unreal: +Z up, cm
        rig.bones.push_back(b);
    }
    rsmt::RigBone finger;
    finger.name = "index_01_l";
    finger.parent = static_cast<int32_t>(parents.size());
    finger.rest_offset = {{0.0f, 0.0f, 5.0f}};
    rig.bones.push_back(finger);
    return rig;
}

void test_retarget(const rsmt::Model &model) {
    rsmt::Retarget rt = V(model.create_retarget(test_rig(model)));
    const uint32_t k = info.joint_count + 2;
    CHECK(rt.info().bone_count == k && rt.pose_floats() == 10 + 4 * k);
    CHECK(rt.info().matched_bones == info.joint_count && rt.info().hips_bone == 1);
    CHECK(V(rt.bone_joint(0)) == -1 && V(rt.bone_joint(1)) == 0 && V(rt.bone_joint(k - 1)) == -1);
    EXPECT_ERROR(rt.bone_joint(k), RSMT_STATUS_INVALID_ARGUMENT);
    CHECK(rt.info().reference == RSMT_REFERENCE_UPRIGHT ||
          rt.info().reference == RSMT_REFERENCE_MODEL_REST);
    for (uint32_t want : {RSMT_REFERENCE_UPRIGHT, RSMT_REFERENCE_MODEL_REST}) {
        rsmt::Rig chosen = test_rig(model);
        chosen.reference = want;
        rsmt::Retarget r2 = V(model.create_retarget(chosen));
        CHECK(r2.info().reference == want);
    }
    {
        rsmt::Rig bad_reference = test_rig(model);
        bad_reference.reference = 7;
        EXPECT_ERROR(model.create_retarget(bad_reference), RSMT_STATUS_INVALID_ARGUMENT);
    }

    rsmt::Character plain = make(model, 5, RSMT_CONVENTION_UNREAL);
    rsmt::Character rigged = V(model.create_character(rt, 5, RSMT_CONVENTION_UNREAL));
    CHECK(rigged.pose_floats() == rt.pose_floats());
    std::vector<float> p = current(plain);
    std::vector<float> r = current(rigged);
    std::vector<float> back(N);
    V(rt.from_rig(r, back, RSMT_CONVENTION_UNREAL));
    CHECK(max_diff(p.data(), back.data(), N) < 1e-3f); // cm
    std::vector<float> target = p;
    target[0] += 150.0f; // 1.5 m forward (Unreal +X, cm)
    std::vector<float> target_rig(rt.pose_floats());
    V(rt.to_rig(target, target_rig, RSMT_CONVENTION_UNREAL));
    rsmt::Target t;
    t.pose = target;
    V(plain.set_target(t));
    t.pose = target_rig;
    V(rigged.set_target(t));
    rsmt::BatchStepper batch;
    std::vector<rsmt::Character> both;
    both.push_back(std::move(plain));
    both.push_back(std::move(rigged));
    float worst = 0.0f;
    bool arrived = false;
    for (int f = 0; f < 100 && !arrived; f++) {
        V(batch.step(both));
        CHECK(batch.flags(0) == batch.flags(1));
        V(rt.from_rig(batch.pose(1), back, RSMT_CONVENTION_UNREAL));
        const float d = max_diff(batch.pose(0).data(), back.data(), N);
        if (d > worst) worst = d;
        arrived = (batch.flags(0) & RSMT_FLAG_ARRIVED) != 0;
    }
    CHECK(arrived);
    CHECK(worst < 0.1f); // cm
    // A rig clip, and the errors.
    std::vector<float> clip;
    for (int i = 0; i < 12; i++) clip.insert(clip.end(), target_rig.begin(), target_rig.end());
    rsmt::Clip c;
    c.poses = clip;
    c.pose_floats = rt.pose_floats();
    c.fps = 30.0f;
    c.convention = RSMT_CONVENTION_UNREAL;
    c.retarget = rt.id();
    V(both[1].set_style_clip(c));
    rsmt::Style st = V(model.create_style(c));
    CHECK(static_cast<bool>(st));
    c.retarget = 0;
    EXPECT_ERROR(model.create_style(c), RSMT_STATUS_WRONG_SIZE);
    EXPECT_ERROR(both[1].push_frame(target), RSMT_STATUS_WRONG_SIZE);
    EXPECT_ERROR(rt.to_rig(target_rig, target_rig, RSMT_CONVENTION_UNREAL), RSMT_STATUS_WRONG_SIZE);
    EXPECT_ERROR(model.create_retarget(rsmt::Rig()), RSMT_STATUS_INVALID_ARGUMENT);
    rsmt::Rig bad = test_rig(model);
    bad.pairs.push_back(std::make_pair(std::string("no-such-joint"), std::string("root")));
    EXPECT_ERROR(model.create_retarget(bad), RSMT_STATUS_INVALID_ARGUMENT);
    bad = test_rig(model);
    bad.bones[1].name = "pelvis_renamed";
    EXPECT_ERROR(model.create_retarget(bad), RSMT_STATUS_INVALID_ARGUMENT);
    bad.pairs.push_back(std::make_pair(V(model.joint_name(0)), std::string("pelvis_renamed")));
    rsmt::Retarget paired = V(model.create_retarget(bad));
    CHECK(paired.info().matched_bones == info.joint_count);
    bad.bones[2].rest_rotation[3] = NAN;
    EXPECT_ERROR(model.create_retarget(bad), RSMT_STATUS_NOT_FINITE);
    // Move semantics: the moved-from map is null; characters keep theirs.
    rsmt::Retarget moved = std::move(rt);
    CHECK(!rt && moved && rt.pose_floats() == 0);
    moved.reset();
    std::vector<float> out(both[1].pose_floats());
    CHECK(V(both[1].step(out)) != 0u);
}

// ABI 1.4: pose(), place(), arrival(), prepare() / prepare_batch(), joint_offsets(),
// convert_pose(), the new ModelInfo fields, zero quaternions and never-issued handles.
void test_api_1_4(const rsmt::Model &model) {
    CHECK(info.bundle_format == 1 || info.bundle_format == 2);
    CHECK(info.verified <= 1 && info.has_pose_range <= 1);
    CHECK(info.bundle_format == 2 || info.verified == 0); // format 1 has no digests

    // pose(): the newest pose without stepping, equal to the last step's output.
    rsmt::Character c = make(model, 41, RSMT_CONVENTION_UNREAL);
    std::vector<float> out = c.make_pose();
    CHECK(V(c.step(out)) == RSMT_FLAG_HOLDING);
    std::vector<float> now = V(c.pose());
    CHECK(now.size() == N && max_diff(now.data(), out.data(), N) == 0.0f);
    std::vector<float> into(N, -1.0f);
    V(c.pose(into));
    CHECK(max_diff(into.data(), out.data(), N) == 0.0f);
    std::vector<float> wrong(N - 1, -7.0f);
    EXPECT_ERROR(c.pose(wrong), RSMT_STATUS_WRONG_SIZE);
    CHECK(wrong[0] == -7.0f);
    EXPECT_ERROR(c.pose(rsmt::Span<float>()), RSMT_STATUS_NULL_ARGUMENT);

    // place(): the root goes where asked (Unreal: cm, +Z up), facing the heading given.
    const std::array<float, 3> spot{{250.0f, -120.0f, 0.0f}};
    const std::array<float, 4> yaw90{{0.0f, 0.0f, 0.70710678f, 0.70710678f}};
    V(c.place(spot, yaw90));
    now = V(c.pose());
    CHECK(std::fabs(now[0] - 250.0f) < 1e-3f && std::fabs(now[1] + 120.0f) < 1e-3f);
    CHECK(std::fabs(std::fabs(now[5]) - 0.70710678f) < 1e-4f &&
          std::fabs(std::fabs(now[6]) - 0.70710678f) < 1e-4f);
    CHECK(max_diff(now.data() + 7, out.data() + 7, N - 7) < 1e-4f); // joints unchanged
    CHECK(V(c.step(out)) == RSMT_FLAG_HOLDING && max_diff(out.data(), now.data(), N) == 0.0f);
    const std::array<float, 4> no_turn{{0.0f, 0.0f, 0.0f, 0.0f}};
    const std::array<float, 3> nowhere{{NAN, 0.0f, 0.0f}};
    EXPECT_ERROR(c.place(spot, no_turn), RSMT_STATUS_INVALID_ARGUMENT);
    EXPECT_ERROR(c.place(nowhere, yaw90), RSMT_STATUS_NOT_FINITE);

    // arrival(): none before an arrival, then sane residuals; a new target clears it.
    CHECK(!V(c.arrival()).has_value());
    std::vector<float> target = now;
    target[0] += 80.0f; // 0.8 m forward (Unreal +X)
    rsmt::Target t;
    t.pose = target;
    t.seconds = 0.6f;
    V(c.set_target(t));
    EXPECT_ERROR(c.place(spot, yaw90), RSMT_STATUS_INVALID_ARGUMENT); // a target pending
    uint32_t flags = V(c.step(out));
    CHECK(flags & RSMT_FLAG_IN_TRANSITION);
    EXPECT_ERROR(c.place(spot, yaw90), RSMT_STATUS_INVALID_ARGUMENT); // mid-transition
    CHECK(!V(c.arrival()).has_value());
    bool out_of_range = (flags & RSMT_FLAG_OUT_OF_RANGE) != 0;
    for (int k = 0; k < 60 && !(flags & RSMT_FLAG_ARRIVED); k++) {
        flags = V(c.step(out));
        out_of_range = out_of_range || (flags & RSMT_FLAG_OUT_OF_RANGE) != 0;
    }
    CHECK(flags & RSMT_FLAG_ARRIVED);
    CHECK(!out_of_range); // the fixture's trained range is wide
    const std::optional<rsmt::Arrival> a = V(c.arrival());
    CHECK(a.has_value());
    if (a) {
        std::printf("arrival: root %.3g m, facing %.3g rad, joint %u %.3g rad\n",
                    static_cast<double>(a->root_distance), static_cast<double>(a->facing_error),
                    a->joint, static_cast<double>(a->max_joint_angle));
        CHECK(std::isfinite(a->root_distance) && a->root_distance >= 0.0f &&
              a->root_distance < 5.0f); // random weights: near the start, not the target
        CHECK(a->facing_error >= 0.0f && a->facing_error <= 3.1416f);
        CHECK(a->max_joint_angle >= 0.0f && a->max_joint_angle <= 3.1416f);
        CHECK(a->joint < info.joint_count);
    }
    V(c.place(spot, yaw90)); // holding again: allowed
    V(c.set_target(t));
    CHECK(!V(c.arrival()).has_value());

    // prepare(): a prepared target gives the poses of an unprepared twin.
    rsmt::Character p = make(model, 42, RSMT_CONVENTION_UNREAL);
    rsmt::Character q = make(model, 42, RSMT_CONVENTION_UNREAL);
    V(p.prepare()); // nothing pending: nothing to do
    V(p.place(spot, yaw90));
    V(q.place(spot, yaw90));
    V(p.set_target(t));
    V(q.set_target(t));
    V(p.prepare());
    V(p.prepare()); // done already
    std::vector<float> pp(N), qq(N);
    float worst = 0.0f;
    for (int k = 0; k < 8; k++) {
        CHECK(V(p.step(pp)) == V(q.step(qq)));
        worst = std::max(worst, max_diff(pp.data(), qq.data(), N));
    }
    std::printf("prepared vs unprepared: max |difference| %.3g cm\n", static_cast<double>(worst));
    CHECK(worst <= 1e-3f); // cm in Unreal units: 1e-5 m

    // prepare_batch(): the same for many characters, with per-character statuses.
    std::vector<rsmt::Character> group;
    group.push_back(make(model, 43));
    group.push_back(make(model, 43));
    group.push_back(make(model, 44)); // nothing pending
    rsmt::Character twin = make(model, 43);
    std::vector<float> start = current(group[0]);
    start[2] += 1.0f;
    t = rsmt::Target();
    t.pose = start;
    t.seconds = 0.8f;
    V(group[0].set_target(t));
    V(group[1].set_target(t));
    V(twin.set_target(t));
    std::vector<rsmt_status> statuses(3, RSMT_STATUS_PANIC);
    V(rsmt::prepare_batch(group, statuses));
    CHECK(statuses[0] == RSMT_STATUS_OK && statuses[1] == RSMT_STATUS_OK &&
          statuses[2] == RSMT_STATUS_OK);
    V(rsmt::prepare_batch(group));
    V(rsmt::prepare_batch(std::vector<rsmt::Character>()));
    worst = 0.0f;
    std::vector<float> ga(N), gb(N);
    for (int k = 0; k < 8; k++) {
        V(group[0].step(ga));
        V(twin.step(gb));
        worst = std::max(worst, max_diff(ga.data(), gb.data(), N));
        V(group[1].step(gb));
        worst = std::max(worst, max_diff(ga.data(), gb.data(), N));
    }
    CHECK(worst <= 1e-5f);
    EXPECT_WRAPPER_ERROR(rsmt::prepare_batch(group, rsmt::Span<rsmt_status>(statuses.data(), 1)),
                         RSMT_STATUS_WRONG_SIZE);
    CHECK(rsmt_destroy_character(group[1].id()) == RSMT_STATUS_OK); // stale behind its back
    EXPECT_ERROR(rsmt::prepare_batch(group, statuses), RSMT_STATUS_PARTIAL);
    CHECK(statuses[0] == RSMT_STATUS_OK && statuses[1] == RSMT_STATUS_STALE_HANDLE &&
          statuses[2] == RSMT_STATUS_OK);
    EXPECT_ERROR(group[1].prepare(), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(group[1].pose(), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(group[1].place(spot, yaw90), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(group[1].arrival(), RSMT_STATUS_STALE_HANDLE);

    // joint_offsets(): 3 per joint, in any convention.
    const std::vector<float> offsets = V(model.joint_offsets());
    const std::vector<float> unity = V(model.joint_offsets(RSMT_CONVENTION_UNITY));
    const std::vector<float> unreal = V(model.joint_offsets(RSMT_CONVENTION_UNREAL));
    CHECK(offsets.size() == 3u * info.joint_count && unity.size() == offsets.size() &&
          unreal.size() == offsets.size());
    bool mirrored = all_finite(offsets), scaled = true;
    for (uint32_t j = 0; j < info.joint_count; j++) {
        mirrored = mirrored && unity[3 * j] == -offsets[3 * j] &&
                   unity[3 * j + 1] == offsets[3 * j + 1] && unity[3 * j + 2] == offsets[3 * j + 2];
        scaled = scaled && std::fabs(unreal[3 * j + 2] - 100.0f * offsets[3 * j + 1]) < 1e-3f;
    }
    CHECK(mirrored && scaled);
    CHECK(offsets[1] > 0.0f); // the hips stand above the root
    EXPECT_ERROR(model.joint_offsets(9), RSMT_STATUS_INVALID_ARGUMENT);

    // convert_pose(): an Unreal character's pose is its native twin's, converted; and back.
    rsmt::Character native = make(model, 45);
    rsmt::Character engine = make(model, 45, RSMT_CONVENTION_UNREAL);
    const std::vector<float> pn = current(native), pu = current(engine);
    const std::vector<float> as_unreal =
        V(rsmt::convert_pose(RSMT_CONVENTION_NATIVE, RSMT_CONVENTION_UNREAL, pn));
    CHECK(as_unreal.size() == N && max_diff(as_unreal.data(), pu.data(), N) < 1e-3f);
    std::vector<float> back(N);
    V(rsmt::convert_pose(RSMT_CONVENTION_UNREAL, RSMT_CONVENTION_NATIVE, as_unreal, back));
    CHECK(max_diff(back.data(), pn.data(), N) < 1e-5f);
    std::vector<float> in_place = pn;
    V(rsmt::convert_pose(RSMT_CONVENTION_NATIVE, RSMT_CONVENTION_UNITY, in_place, in_place));
    V(rsmt::convert_pose(RSMT_CONVENTION_UNITY, RSMT_CONVENTION_NATIVE, in_place, in_place));
    CHECK(max_diff(in_place.data(), pn.data(), N) < 1e-6f);
    EXPECT_ERROR(rsmt::convert_pose(0, 1, rsmt::Span<const float>(pn.data(), N - 1)),
                 RSMT_STATUS_WRONG_SIZE);
    EXPECT_ERROR(rsmt::convert_pose(0, 7, pn), RSMT_STATUS_INVALID_ARGUMENT);
    EXPECT_WRAPPER_ERROR(rsmt::convert_pose(0, 1, pn, rsmt::Span<float>(back.data(), N - 1)),
                         RSMT_STATUS_WRONG_SIZE);
    std::vector<float> nan_pose = pn;
    nan_pose[3] = NAN;
    EXPECT_ERROR(rsmt::convert_pose(0, 1, nan_pose, back), RSMT_STATUS_NOT_FINITE);

    // A zero quaternion in an incoming pose is refused; never-issued handles are stale.
    std::vector<float> zero_quat = pn;
    for (int k = 0; k < 4; k++) zero_quat[10 + 4 * 2 + k] = 0.0f;
    t = rsmt::Target();
    t.pose = zero_quat;
    EXPECT_ERROR(native.set_target(t), RSMT_STATUS_INVALID_ARGUMENT);
    CHECK(rsmt::last_error().find("joint 2") != std::string::npos);
    EXPECT_ERROR(native.push_frame(zero_quat), RSMT_STATUS_INVALID_ARGUMENT);
    rsmt::Character never = rsmt::Character::adopt(
        (static_cast<uint64_t>(3) << 56) | (static_cast<uint64_t>(999) << 32) | 4242u,
        static_cast<uint32_t>(N));
    EXPECT_ERROR(never.pose(), RSMT_STATUS_STALE_HANDLE);
    EXPECT_ERROR(never.step(out), RSMT_STATUS_STALE_HANDLE);
    (void)never.release();

    // Retargeted characters give their pose in the rig's layout.
    rsmt::Retarget rt = V(model.create_retarget(test_rig(model)));
    rsmt::Character rigged = V(model.create_character(rt, 46, RSMT_CONVENTION_UNREAL));
    std::vector<float> rig_out(rt.pose_floats());
    V(rigged.step(rig_out));
    const std::vector<float> rig_now = V(rigged.pose());
    CHECK(rig_now.size() == rt.pose_floats() &&
          max_diff(rig_now.data(), rig_out.data(), rig_out.size()) == 0.0f);
}

} // namespace

// ABI 1.6: rsmt::BatchJob against BatchStepper, bit for bit: 80 characters (every seventh
// holding) stepped and advanced, the parts on three std::threads through step() / advance(),
// then by hand in reverse order, the misuse errors and move semantics.
void test_batch_job(const rsmt::Model &model) {
    const int K = 80;
    std::vector<rsmt::Character> serial, jobbed;
    for (int i = 0; i < K; i++) {
        serial.push_back(make(model, static_cast<uint64_t>(300 + i)));
        jobbed.push_back(make(model, static_cast<uint64_t>(300 + i)));
        std::vector<float> cur = current(serial[i]);
        if (i % 7 == 6) continue; // holds
        cur[2] += 1.0f + 0.01f * static_cast<float>(i);
        rsmt::Target t;
        t.pose = cur;
        t.seconds = 0.6f + 0.02f * static_cast<float>(i % 20);
        V(serial[i].set_target(t));
        V(jobbed[i].set_target(t));
    }
    const auto pool = [](uint32_t parts, const auto &run) { test::parallel_for(parts, run); };
    rsmt::BatchStepper stepper;
    rsmt::BatchJob job = V(rsmt::BatchJob::create());
    CHECK(static_cast<bool>(job) && job.id() != 0);
    bool same = true;
    uint32_t most = 0;
    for (int frame = 0; frame < 10; frame++) {
        if (frame % 2 == 0) {
            V(stepper.step(serial));
            V(job.step(jobbed, pool));
        } else {
            const float dt = frame % 4 == 1 ? 1.0f / 30.0f : 0.05f;
            V(stepper.advance(serial, dt));
            V(job.advance(jobbed, dt, pool));
        }
        most = std::max(most, job.parts());
        same = same && job.size() == stepper.size() && job.stride() == stepper.stride() &&
               std::memcmp(job.poses().data(), stepper.poses().data(),
                           stepper.poses().size() * sizeof(float)) == 0;
        for (int i = 0; i < K; i++)
            same = same && job.flags(i) == stepper.flags(i) && job.status(i) == stepper.status(i);
    }
    std::printf("BatchJob vs BatchStepper, %d characters x 10 frames, up to %u parts: %s\n", K,
                most, same ? "the same bits" : "DIFFERENT");
    CHECK(same && most >= 2);

    // By hand, last part first; finishing early and running a part twice are errors.
    const uint32_t parts = V(job.prepare_step(jobbed));
    CHECK(parts == job.parts() && parts >= 2);
    CHECK(job.run_part(parts) == RSMT_STATUS_INVALID_ARGUMENT);
    for (uint32_t i = parts; i-- > 1;) CHECK(job.run_part(i) == RSMT_STATUS_OK);
    EXPECT_ERROR(job.finish(), RSMT_STATUS_INVALID_ARGUMENT); // part 0 has not run
    CHECK(job.run_part(0) == RSMT_STATUS_OK);
    CHECK(job.run_part(0) == RSMT_STATUS_INVALID_ARGUMENT);
    V(job.finish());
    V(stepper.step(serial));
    CHECK(std::memcmp(job.poses().data(), stepper.poses().data(),
                      stepper.poses().size() * sizeof(float)) == 0);
    EXPECT_ERROR(job.finish(), RSMT_STATUS_INVALID_ARGUMENT); // not prepared

    // Move-only: the moved-from job is null, and a null job's calls fail.
    rsmt::BatchJob moved = std::move(job);
    CHECK(!job && static_cast<bool>(moved));
    EXPECT_ERROR(job.prepare_step(jobbed), RSMT_STATUS_NULL_HANDLE);
    CHECK(job.run_part(0) == RSMT_STATUS_NULL_HANDLE);
    moved.reset();
    CHECK(!moved);
}

int main(int argc, char **argv) {
    const char *path = argc > 1 ? argv[1] : "tests/fixtures/tiny.rsmt";
    std::printf("rsmt.hpp as C++%ld, %s, span: %s\n", static_cast<long>(__cplusplus / 100 % 100),
#if defined(RSMT_NO_EXCEPTIONS)
                "no exceptions (rsmt::Result)",
#else
                "exceptions",
#endif
                rsmt::uses_std_span ? "std::span" : "rsmt minimal span");
#if !defined(RSMT_NO_EXCEPTIONS)
    try {
#endif
        rsmt::Result<rsmt::Model> loaded = [&]() -> rsmt::Result<rsmt::Model> {
#if defined(RSMT_NO_EXCEPTIONS)
            return rsmt::Model::load(path);
#else
            try {
                return rsmt::Model::load(path);
            } catch (const rsmt::Error &e) {
                return e;
            }
#endif
        }();
        if (!loaded) {
            std::printf("cannot load %s: %s\n0 passed, 1 failed\n", path,
                        loaded.error().message().c_str());
            return 1;
        }
        rsmt::Model model = std::move(loaded).value();
        info = V(model.info());
        N = info.pose_floats;
        test_library();
        test_model_queries(model);
        test_arrival(model);
        test_styles(model);
        test_move_semantics(path);
        test_batch(model);
        test_advance_batch(model);
        test_batch_job(model);
        test_save_restore(model);
        test_errors(model, path);
        test_retarget(model);
        test_api_1_4(model);
        test_destroy_all(path);
#if !defined(RSMT_NO_EXCEPTIONS)
    } catch (const rsmt::Error &e) {
        std::printf("FAILED: unexpected rsmt::Error %u: %s\n", static_cast<unsigned>(e.status()),
                    e.what());
        failed++;
    }
#endif
    std::printf("%d passed, %d failed\n", passed, failed);
    return failed == 0 ? 0 : 1;
}
