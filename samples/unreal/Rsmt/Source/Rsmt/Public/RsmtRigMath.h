// Engine-free helpers of the Unreal plugin, over rsmt.hpp: the bookkeeping that
// URsmtSubsystem and URsmtCharacterComponent do, with no Unreal types, so that
// tests/native/cpp_binding.rs builds and runs it with g++ against the real library
// (tests/cpp/unreal_math_test.cpp).
//
// Everything is in the Unreal convention (actor space: left-handed, +Z up, +X front,
// centimetres): the rig poses of a character created with RSMT_CONVENTION_UNREAL.
#pragma once

#include "rsmt.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

namespace rsmt {
namespace ue {

struct Vec3 {
    float x = 0, y = 0, z = 0;
};

/// x, y, z, w.
struct Quat {
    float x = 0, y = 0, z = 0, w = 1;
};

inline Quat mul(const Quat &a, const Quat &b) {
    return {a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y, a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
            a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w, a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z};
}
inline Quat inverse(const Quat &q) { return {-q.x, -q.y, -q.z, q.w}; }
inline Quat normalized(const Quat &q) {
    const float n = std::sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w);
    return n > 0 ? Quat{q.x / n, q.y / n, q.z / n, q.w / n} : Quat{};
}
inline Vec3 rotate(const Quat &q, const Vec3 &v) {
    const float tx = 2 * (q.y * v.z - q.z * v.y), ty = 2 * (q.z * v.x - q.x * v.z), tz = 2 * (q.x * v.y - q.y * v.x);
    return {v.x + q.w * tx + (q.y * tz - q.z * ty), v.y + q.w * ty + (q.z * tx - q.x * tz),
            v.z + q.w * tz + (q.x * ty - q.y * tx)};
}
/// A turn of `radians` about Unreal's up axis (+Z).
inline Quat yaw(float radians) { return {0, 0, std::sin(radians / 2), std::cos(radians / 2)}; }
/// The yaw of a rotation's front (+X) on the ground, radians.
inline float yaw_angle(const Quat &q) {
    const Vec3 f = rotate(q, {1, 0, 0});
    return std::atan2(f.y, f.x);
}
/// Fields of a rig pose (10 + 4*K floats).
inline Vec3 root_position(const float *p) { return {p[0], p[1], p[2]}; }
inline Quat root_rotation(const float *p) { return {p[3], p[4], p[5], p[6]}; }
inline Vec3 hips_position(const float *p) { return {p[7], p[8], p[9]}; }
inline Quat local(const float *p, size_t bone) {
    const float *q = p + 10 + 4 * bone;
    return {q[0], q[1], q[2], q[3]};
}
inline void set_root(float *p, const Vec3 &pos, const Quat &rot) {
    p[0] = pos.x, p[1] = pos.y, p[2] = pos.z;
    p[3] = rot.x, p[4] = rot.y, p[5] = rot.z, p[6] = rot.w;
}

/// A parent-first order of bones with these parents (empty when they form a cycle).
inline std::vector<int32_t> parent_first_order(const std::vector<int32_t> &parents) {
    std::vector<int32_t> order;
    std::vector<bool> placed(parents.size(), false);
    for (size_t pass = 0; pass < parents.size() && order.size() < parents.size(); pass++)
        for (size_t k = 0; k < parents.size(); k++)
            if (!placed[k] && (parents[k] < 0 || placed[static_cast<size_t>(parents[k])])) {
                placed[k] = true;
                order.push_back(static_cast<int32_t>(k));
            }
    if (order.size() != parents.size()) order.clear();
    return order;
}

/// Where rsmt's world sits in the engine's (a yaw about +Z and an offset), fixed when a
/// character starts so that its start pose appears at the actor.
struct RootFrame {
    Quat turn;
    Vec3 offset;
    static RootFrame align(const Vec3 &actor_pos, const Quat &actor_rot, const Vec3 &pose_pos, const Quat &pose_rot) {
        RootFrame f;
        f.turn = yaw(yaw_angle(actor_rot) - yaw_angle(pose_rot));
        const Vec3 r = rotate(f.turn, pose_pos);
        f.offset = {actor_pos.x - r.x, actor_pos.y - r.y, actor_pos.z - r.z};
        return f;
    }
    Vec3 to_engine(const Vec3 &p) const {
        const Vec3 r = rotate(turn, p);
        return {r.x + offset.x, r.y + offset.y, r.z + offset.z};
    }
    Quat to_engine(const Quat &q) const { return mul(turn, q); }
    Vec3 from_engine(const Vec3 &p) const {
        return rotate(inverse(turn), {p.x - offset.x, p.y - offset.y, p.z - offset.z});
    }
    Quat from_engine(const Quat &q) const { return mul(inverse(turn), q); }
};

/// Characters advanced together by engine time, one batch per engine frame: the library's clock
/// steps each character's model frames at its fps (at most one second of them per call; a longer
/// stall is dropped) and interpolates the pose shown between its last two model frames. In one
/// rsmt_advance_batch call (advance), or as a batch job whose parts the engine's workers run
/// (advance_parallel; the same poses to the bit). Holds the characters by handle (they are owned
/// elsewhere) and its batch job.
class CharacterSet {
  public:
    CharacterSet() = default;
    CharacterSet(const CharacterSet &) = delete;
    CharacterSet &operator=(const CharacterSet &) = delete;
    ~CharacterSet() {
        if (job_ != 0) rsmt_destroy_batch_job(job_);
    }

    /// Adds a character (whose poses have `pose_floats` floats); returns its slot.
    size_t add(const Character &c) {
        Entry e;
        e.handle = c.id();
        e.shown.assign(c.pose_floats(), 0.0f);
        entries_.push_back(std::move(e));
        return entries_.size() - 1;
    }
    void remove(rsmt_character handle) {
        entries_.erase(std::remove_if(entries_.begin(), entries_.end(),
                                      [&](const Entry &e) { return e.handle == handle; }),
                       entries_.end());
    }
    size_t size() const { return entries_.size(); }

    /// Advances every character by `dt_seconds` of engine time (a NaN, infinite or negative dt
    /// advances nothing); returns the characters that failed (their poses stay as they were).
    std::vector<rsmt_character> advance(float dt_seconds) {
        const size_t stride = begin(dt_seconds);
        if (stride == 0) return {};
        rsmt_advance_batch(handles_.data(), handles_.size(), dt_seconds, poses_.data(), stride,
                           nullptr, status_.data());
        return collect(stride);
    }

    /// advance() as a batch job (ABI 1.6): `parallel_for(parts, run)` must call `run(i)` for
    /// every i in [0, parts), on any threads, and return when all have returned (Unreal's
    /// ParallelFor); each run(i) is one rsmt_run_job_part call. The same poses as advance(), to
    /// the bit: the library cuts the parts from the batch, not from the threads.
    template <class ParallelFor>
    std::vector<rsmt_character> advance_parallel(float dt_seconds, ParallelFor &&parallel_for) {
        const size_t stride = begin(dt_seconds);
        if (stride == 0) return {};
        if (job_ == 0 && rsmt_create_batch_job(&job_) != RSMT_STATUS_OK) return collect(stride);
        uint32_t parts = 0;
        if (rsmt_prepare_advance_job(job_, handles_.data(), handles_.size(), dt_seconds, stride,
                                     &parts) == RSMT_STATUS_OK) {
            const rsmt_batch_job job = job_;
            parallel_for(parts, [job](uint32_t i) { rsmt_run_job_part(job, i); });
            const rsmt_status s = rsmt_finish_job(job_, poses_.data(), nullptr, status_.data());
            if (s != RSMT_STATUS_OK && s != RSMT_STATUS_PARTIAL) {
                // Refused (a part that did not run) or nothing stepped: a fresh job next time,
                // and the characters let go.
                rsmt_destroy_batch_job(job_);
                job_ = 0;
            }
        }
        return collect(stride);
    }

    /// The newest model frame of `handle`, where a new target starts from (false before its
    /// first advance).
    bool latest(rsmt_character handle, std::vector<float> &out) const {
        const Entry *e = find(handle);
        if (!e || !e->advanced) return false;
        out.resize(e->shown.size());
        return rsmt_get_pose(handle, out.data(), out.size()) == RSMT_STATUS_OK;
    }
    /// The pose of `handle` the last advance showed, between its last two model frames (false
    /// before its first advance).
    bool sample(rsmt_character handle, std::vector<float> &out) const {
        const Entry *e = find(handle);
        if (!e || !e->advanced) return false;
        out = e->shown;
        return true;
    }

  private:
    struct Entry {
        rsmt_character handle = 0;
        std::vector<float> shown;
        bool advanced = false;
    };
    const Entry *find(rsmt_character h) const {
        for (const Entry &e : entries_)
            if (e.handle == h) return &e;
        return nullptr;
    }
    /// Sizes the batch buffers for a call by `dt_seconds`; returns the pose stride, or 0 when
    /// there is nothing to advance.
    size_t begin(float dt_seconds) {
        const size_t n = entries_.size();
        if (n == 0 || !(dt_seconds >= 0) || !std::isfinite(dt_seconds)) return 0;
        size_t stride = 1;
        for (const Entry &e : entries_) stride = (std::max)(stride, e.shown.size());
        handles_.resize(n);
        for (size_t i = 0; i < n; i++) handles_[i] = entries_[i].handle;
        poses_.assign(n * stride, 0.0f);
        // The calls write every status unless they refuse their arguments; then all have failed.
        status_.assign(n, RSMT_STATUS_INVALID_ARGUMENT);
        return stride;
    }
    /// Takes the shown poses of the characters that advanced; returns those that failed.
    std::vector<rsmt_character> collect(size_t stride) {
        std::vector<rsmt_character> failed;
        for (size_t i = 0; i < entries_.size(); i++) {
            Entry &e = entries_[i];
            if (status_[i] != RSMT_STATUS_OK) {
                failed.push_back(e.handle);
                continue;
            }
            const auto from = poses_.begin() + static_cast<std::ptrdiff_t>(i * stride);
            std::copy(from, from + static_cast<std::ptrdiff_t>(e.shown.size()), e.shown.begin());
            e.advanced = true;
        }
        return failed;
    }
    std::vector<Entry> entries_;
    std::vector<rsmt_character> handles_;
    std::vector<float> poses_;
    std::vector<rsmt_status> status_;
    rsmt_batch_job job_ = 0;
};

} // namespace ue
} // namespace rsmt
