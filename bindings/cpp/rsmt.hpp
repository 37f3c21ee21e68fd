// rsmt.hpp: a header-only C++17/C++20 RAII wrapper over the rsmt C API (include/rsmt.h).
//
// OWNERSHIP
//   rsmt::Model, rsmt::Style and rsmt::Character each own one C handle (a 64-bit id). They are
//   move-only: moving leaves the source null (id() == 0, operator bool false), and destroying
//   or resetting a null object does nothing. The destructor calls rsmt_destroy_model / _style /
//   _character and ignores the result (a handle already invalidated by rsmt::destroy_all() just
//   gives RSMT_STATUS_STALE_HANDLE there). Objects are reference-counted inside the library: a
//   Character keeps its model and style alive, so a Model or Style object may be destroyed
//   while characters made from it still run.
//
// ERRORS
//   By default every failing call throws rsmt::Error, which carries the rsmt_status and the
//   library's detailed message (rsmt_last_error, read on the calling thread right after the
//   failure). Define RSMT_NO_EXCEPTIONS before including this header (it is defined for you
//   when exceptions are off: -fno-exceptions, /EHs-) and every function that can fail returns
//   rsmt::Result<T> instead: an expected-like value holding either the T or the rsmt::Error.
//   rsmt::Ret<T> names the return type of the active mode (T, or Result<T>; for void: void, or
//   Result<void>). A few checks are the wrapper's own (a pose span whose size is not a whole
//   number of poses, batch buffers too small); those errors carry a message starting
//   "rsmt.hpp:" and the status the library would use (RSMT_STATUS_WRONG_SIZE, ...).
//
// UNITS AND LAYOUTS (as include/rsmt.h)
//   Time: one step is one model frame, 1 / ModelInfo::fps seconds; durations are seconds.
//   Lengths: metres (centimetres for characters in RSMT_CONVENTION_UNREAL).
//   A pose is 10 + 4*J floats (ModelInfo::pose_floats): root position (3), root rotation
//   quaternion x y z w (4), hips position relative to the root in the root's frame (3), then one
//   local rotation quaternion x y z w per joint in model joint order. Arrays of poses (clips,
//   histories, batch outputs) are frame-major: pose f starts at f * pose_floats.
//
// SPANS
//   rsmt::Span<T> is std::span<T> when the standard library has it (__cpp_lib_span, C++20),
//   else a minimal view with the same basic interface (data(), size(), begin(), end(),
//   operator[]) that converts from std::vector, std::array and C arrays, so this header builds
//   as C++17 for older engines. Define RSMT_HPP_MINIMAL_SPAN to force the minimal one. The
//   library only reads or writes a span during the call; nothing is kept.
//
// THREADING
//   As the C API: models and styles may be shared by any thread; different characters may be
//   used concurrently from different threads; one character must not be used by two threads at
//   once. Error messages are per thread. rsmt::BatchJob runs one batch step in parts on your
//   job system's workers (run_part from any threads at once), with the bits of BatchStepper.
//
// ENGINE MACROS
//   No name here is one that Unreal (check, verify, ensure, TEXT, PI, ...) or <windows.h>
//   (min, max, near, far, ERROR, IN, OUT, ...) defines as a macro, so the header may follow
//   CoreMinimal.h or <windows.h> (tests/cpp/engine_macros_test.cpp). X11's Status macro would
//   break rsmt::Status: include this header before <X11/Xlib.h>.
#ifndef RSMT_HPP
#define RSMT_HPP

#include "rsmt.h"

#include <array>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <optional>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#if defined(__has_include)
#if __has_include(<version>)
#include <version>
#endif
#endif

#if defined(__cpp_lib_span) && !defined(RSMT_HPP_MINIMAL_SPAN)
#include <span>
#define RSMT_HPP_STD_SPAN 1
#else
#define RSMT_HPP_STD_SPAN 0
#endif

#if !defined(RSMT_NO_EXCEPTIONS) && !defined(__cpp_exceptions) && !defined(__EXCEPTIONS) && \
    !defined(_CPPUNWIND)
#define RSMT_NO_EXCEPTIONS 1
#endif

namespace rsmt {

// ---------------------------------------------------------------------------------------------
// Span

#if RSMT_HPP_STD_SPAN
/// A borrowed, contiguous view: std::span<T>.
template <class T>
using Span = std::span<T>;
#else
/// A borrowed, contiguous view (a minimal std::span for C++17): a pointer and a size.
template <class T>
class Span {
    template <class C, class U>
    using compatible = std::enable_if_t<
        std::is_convertible<std::remove_pointer_t<decltype(std::declval<C &>().data())> (*)[],
                            U (*)[]>::value &&
            std::is_convertible<decltype(std::declval<C &>().size()), std::size_t>::value,
        int>;

  public:
    using element_type = T;
    using value_type = std::remove_cv_t<T>;
    using size_type = std::size_t;
    using pointer = T *;
    using reference = T &;
    using iterator = T *;

    constexpr Span() noexcept = default;
    constexpr Span(T *data, std::size_t size) noexcept : data_(data), size_(size) {}
    template <std::size_t N>
    constexpr Span(T (&array)[N]) noexcept : data_(array), size_(N) {}
    /// From a container with data() and size() (std::vector, std::array, std::string, ...).
    template <class C, class U = T, std::enable_if_t<!std::is_const<U>::value, int> = 0,
              compatible<C, U> = 0>
    constexpr Span(C &container) noexcept : data_(container.data()), size_(container.size()) {}
    /// A view of const elements also binds to const and temporary containers.
    template <class C, class U = T, std::enable_if_t<std::is_const<U>::value, int> = 0,
              compatible<const C, U> = 0>
    constexpr Span(const C &container) noexcept
        : data_(container.data()), size_(container.size()) {}
    template <class U, std::enable_if_t<std::is_convertible<U (*)[], T (*)[]>::value, int> = 0>
    constexpr Span(const Span<U> &other) noexcept : data_(other.data()), size_(other.size()) {}

    constexpr T *data() const noexcept { return data_; }
    constexpr std::size_t size() const noexcept { return size_; }
    constexpr std::size_t size_bytes() const noexcept { return size_ * sizeof(T); }
    constexpr bool empty() const noexcept { return size_ == 0; }
    constexpr T &operator[](std::size_t i) const noexcept { return data_[i]; }
    constexpr T *begin() const noexcept { return data_; }
    constexpr T *end() const noexcept { return data_ + size_; }
    constexpr Span subspan(std::size_t offset, std::size_t count) const noexcept {
        return Span(data_ + offset, count);
    }

  private:
    T *data_ = nullptr;
    std::size_t size_ = 0;
};
#endif

/// True when rsmt::Span is std::span.
constexpr bool uses_std_span = RSMT_HPP_STD_SPAN != 0;

// ---------------------------------------------------------------------------------------------
// Status, messages, errors

/// The C status enum (RSMT_STATUS_OK = 0, ...).
using Status = rsmt_status;

/// The library's static description of a status ("some items of a batched call failed", ...).
inline const char *status_string(Status status) noexcept {
    return rsmt_status_string(static_cast<uint32_t>(status));
}

/// This thread's detailed message of its last failing rsmt_* call ("" when none failed).
inline std::string last_error() {
    size_t needed = 0;
    rsmt_last_error(nullptr, 0, &needed);
    if (needed <= 1) return std::string();
    std::string message(needed, '\0');
    rsmt_last_error(&message[0], message.size(), &needed);
    message.resize(std::strlen(message.c_str()));
    return message;
}

/// A failed call: its status and the library's message. Thrown by default; held by Result<T>
/// under RSMT_NO_EXCEPTIONS. what() is the message (or the status description when empty).
class Error : public std::runtime_error {
  public:
    Error(Status status, const std::string &message)
        : std::runtime_error(message.empty() ? std::string(status_string(status)) : message),
          status_(status), message_(message) {}

    /// The status of the call, never RSMT_STATUS_OK.
    Status status() const noexcept { return status_; }
    /// The library's message (rsmt_last_error right after the failure), or the wrapper's own
    /// ("rsmt.hpp: ...") for checks done here.
    const std::string &message() const noexcept { return message_; }

    /// An Error of `status` with this thread's last library message.
    static Error from_library(Status status) { return Error(status, last_error()); }

  private:
    Status status_;
    std::string message_;
};

/// Either a T or an Error (the return type of failing calls under RSMT_NO_EXCEPTIONS).
/// value() / operator* on an error calls std::abort(); test has_value() first.
template <class T>
class
#if defined(RSMT_NO_EXCEPTIONS)
    [[nodiscard]]
#endif
    Result {
  public:
    Result(T value) : ok_(true), value_(std::move(value)), error_(RSMT_STATUS_OK, "") {}
    Result(Error error) : ok_(false), value_(), error_(std::move(error)) {}

    bool has_value() const noexcept { return ok_; }
    explicit operator bool() const noexcept { return ok_; }
    T &value() & { abort_if_error(); return value_; }
    const T &value() const & { abort_if_error(); return value_; }
    T &&value() && { abort_if_error(); return std::move(value_); }
    T &operator*() & { return value(); }
    const T &operator*() const & { return value(); }
    T &&operator*() && { return std::move(*this).value(); }
    T *operator->() { return &value(); }
    const T *operator->() const { return &value(); }
    template <class U>
    T value_or(U &&fallback) const & {
        return ok_ ? value_ : static_cast<T>(std::forward<U>(fallback));
    }
    /// The error; status() is RSMT_STATUS_OK when there is a value.
    const Error &error() const noexcept { return error_; }
    Status status() const noexcept { return error_.status(); }

  private:
    void abort_if_error() const {
        if (!ok_) std::abort();
    }
    bool ok_;
    T value_;
    Error error_;
};

/// Result of a call that returns nothing.
template <>
class
#if defined(RSMT_NO_EXCEPTIONS)
    [[nodiscard]]
#endif
    Result<void> {
  public:
    Result() : ok_(true), error_(RSMT_STATUS_OK, "") {}
    Result(Error error) : ok_(false), error_(std::move(error)) {}
    bool has_value() const noexcept { return ok_; }
    explicit operator bool() const noexcept { return ok_; }
    void value() const {
        if (!ok_) std::abort();
    }
    const Error &error() const noexcept { return error_; }
    Status status() const noexcept { return error_.status(); }

  private:
    bool ok_;
    Error error_;
};

#if defined(RSMT_NO_EXCEPTIONS)
/// The return type of a failing call in this mode: Result<T>.
template <class T>
using Ret = Result<T>;
#else
/// The return type of a failing call in this mode: T (errors are thrown as rsmt::Error).
template <class T>
using Ret = T;
#endif

namespace detail {
inline Ret<void> ok() {
#if defined(RSMT_NO_EXCEPTIONS)
    return Result<void>();
#endif
}
#if !defined(RSMT_NO_EXCEPTIONS)
[[noreturn]] inline void raise(Error error) { throw error; }
#endif
} // namespace detail

} // namespace rsmt

// Internal: on a failing status, throw, or return the Result holding the error.
#if defined(RSMT_NO_EXCEPTIONS)
#define RSMT_HPP_FAIL_(error) return (error)
#else
#define RSMT_HPP_FAIL_(error) ::rsmt::detail::raise(error)
#endif
#define RSMT_HPP_CHECK_(call)                                                                 \
    do {                                                                                      \
        const ::rsmt::Status rsmt_hpp_status_ = (call);                                       \
        if (rsmt_hpp_status_ != RSMT_STATUS_OK) {                                             \
            RSMT_HPP_FAIL_(::rsmt::Error::from_library(rsmt_hpp_status_));                    \
        }                                                                                     \
    } while (0)
#define RSMT_HPP_REQUIRE_(cond, status, text)                                                 \
    do {                                                                                      \
        if (!(cond)) {                                                                        \
            RSMT_HPP_FAIL_(::rsmt::Error((status), std::string("rsmt.hpp: ") + (text)));      \
        }                                                                                     \
    } while (0)

namespace rsmt {

// ---------------------------------------------------------------------------------------------
// Library-wide calls

/// The library's ABI version, (major << 16) | minor.
inline uint32_t abi_version() noexcept { return rsmt_abi_version(); }

/// True when a library of ABI version `library` serves a header of `major`.`minor`: equal
/// majors, library minor >= header minor.
inline bool abi_compatible(uint32_t library, uint32_t major, uint32_t minor) noexcept {
    return (library >> 16) == major && (library & 0xFFFFu) >= minor;
}

/// True when the loaded library can serve this header (check it at start-up).
inline bool abi_compatible() noexcept {
    return abi_compatible(rsmt_abi_version(), RSMT_ABI_VERSION_MAJOR, RSMT_ABI_VERSION_MINOR);
}

/// The library version, e.g. "0.1.0 (tract-onnx 0.23.10)".
inline const char *version_string() noexcept { return rsmt_version_string(); }

/// Destroys every model, style and character (engine domain reloads). Every wrapper object
/// then holds a stale handle: its destructor's destroy call fails harmlessly. Must not overlap
/// any other rsmt call.
inline Ret<void> destroy_all() {
    RSMT_HPP_CHECK_(rsmt_destroy_all());
    return detail::ok();
}

/// Converts one pose (`10 + 4*k` floats for a skeleton of k joints) from convention `from` into
/// `to` (RSMT_CONVENTION_*): positions change axes and units, rotations axes and handedness;
/// joint order and rest poses are untouched (Retarget maps between skeletons). `pose_out` must
/// have as many floats as `pose` and may be the same buffer. On error `pose_out` is unchanged.
inline Ret<void> convert_pose(uint32_t from, uint32_t to, Span<const float> pose,
                              Span<float> pose_out) {
    RSMT_HPP_REQUIRE_(pose_out.size() == pose.size(), RSMT_STATUS_WRONG_SIZE,
                      "pose_out must have as many floats as pose");
    RSMT_HPP_CHECK_(rsmt_convert_pose(from, to, pose.data(), pose_out.data(), pose.size()));
    return detail::ok();
}

/// As convert_pose(from, to, pose, pose_out), into a new buffer.
inline Ret<std::vector<float>> convert_pose(uint32_t from, uint32_t to, Span<const float> pose) {
    std::vector<float> out(pose.size());
    RSMT_HPP_CHECK_(rsmt_convert_pose(from, to, pose.data(), out.data(), out.size()));
    return out;
}

/// Model facts (rsmt_model_info): joint_count J, pose_floats (10 + 4*J), fps, the duration
/// range in model frames, style clip frame limits, built-in style and start counts, ...
using ModelInfo = rsmt_model_info;

/// rsmt_character_desc with the library defaults (struct_size set): native convention, seed 0,
/// the model's first start clip and first built-in style, noise scale 1.
inline rsmt_character_desc character_desc_default() noexcept {
    rsmt_character_desc desc;
    std::memset(&desc, 0, sizeof desc);
    desc.struct_size = static_cast<uint32_t>(sizeof desc);
    if (rsmt_character_desc_default(&desc) != RSMT_STATUS_OK) desc.noise_scale = 1.0f;
    return desc;
}

/// rsmt_target_desc with the library defaults (struct_size set, seconds 1, no flags).
inline rsmt_target_desc target_desc_default() noexcept {
    rsmt_target_desc desc;
    std::memset(&desc, 0, sizeof desc);
    desc.struct_size = static_cast<uint32_t>(sizeof desc);
    if (rsmt_target_desc_default(&desc) != RSMT_STATUS_OK) desc.seconds = 1.0f;
    return desc;
}

/// A borrowed clip: `poses` holds whole poses of `pose_floats` floats (frame-major), sampled at
/// `fps` frames per second, in `convention` (RSMT_CONVENTION_*). Only read during the call
/// that takes it.
struct Clip {
    Span<const float> poses;
    uint32_t pose_floats = 0;
    float fps = 0.0f;
    uint32_t convention = RSMT_CONVENTION_NATIVE;
    /// The poses are rig poses of this retarget map (Retarget::id()); 0 for model joints.
    rsmt_retarget retarget = 0;
};

/// One bone of a user rig (see Rig).
struct RigBone {
    std::string name;
    /// Another bone's index, or -1 for a bone without a parent (relative to the character root).
    int32_t parent = -1;
    /// Rest local rotation x, y, z, w.
    std::array<float, 4> rest_rotation{{0.0f, 0.0f, 0.0f, 1.0f}};
    /// Rest local position relative to the parent, engine units.
    std::array<float, 3> rest_offset{{0.0f, 0.0f, 0.0f}};
};

/// A user rig for Model::create_retarget: bones as the engine stores them, in `convention`.
/// Bones are matched to the model's joints by name (Mixamo, UE Mannequin, Unity / Godot
/// humanoid names are known; `pairs` (model joint, rig bone) are matched first); bones without
/// a joint keep their rest pose. Only read during the call.
struct Rig {
    std::vector<RigBone> bones;
    std::vector<std::pair<std::string, std::string>> pairs;
    uint32_t convention = RSMT_CONVENTION_NATIVE;
    /// Rig lengths per model length; 0 derives it from the hip heights.
    float scale = 0.0f;
    /// The model posture the rest pose is matched against (sets each bone's roll about its own
    /// axis): RSMT_REFERENCE_AUTO, _UPRIGHT (rigs resting in a T- or A-pose) or _MODEL_REST
    /// (rigs built from the model's own skeleton).
    uint32_t reference = RSMT_REFERENCE_AUTO;
};

/// A transition request for Character::set_target.
struct Target {
    /// The pose to arrive at (pose_floats floats, the character's convention).
    Span<const float> pose;
    /// Duration in seconds; rounded to model frames and clamped to the model's range.
    float seconds = 1.0f;
    /// The pose one model frame before the target (gives its motion), or empty.
    Span<const float> prev;
    /// Use root_velocity for the target's motion (prev must be empty).
    bool use_root_velocity = false;
    /// Root velocity at the target, engine units per second (m/s; cm/s for Unreal).
    std::array<float, 3> root_velocity{{0.0f, 0.0f, 0.0f}};
};

/// The root's motion between the last two emitted poses, in the character's convention.
struct RootMotion {
    /// World displacement of the root (metres; centimetres for Unreal).
    std::array<float, 3> position{{0.0f, 0.0f, 0.0f}};
    /// Rotation change (x, y, z, w), a turn about the up axis.
    std::array<float, 4> rotation{{0.0f, 0.0f, 0.0f, 1.0f}};
};

/// How far a transition's last pose ended from its target (Character::arrival; rsmt_arrival).
/// The networks aim at the target and nothing snaps the pose onto it: check these numbers (or
/// blend the last frames yourself) when a game needs the exact target.
struct Arrival {
    /// Distance between the arrival pose's root and the target's, metres (whatever the
    /// convention).
    float root_distance = 0.0f;
    /// Angle between their root headings about the up axis, radians in [0, pi].
    float facing_error = 0.0f;
    /// The largest angle between a joint's local rotation and the target's, radians in [0, pi],
    /// and that joint (model joint order).
    float max_joint_angle = 0.0f;
    uint32_t joint = 0;
};

class Model;
class Character;

// ---------------------------------------------------------------------------------------------
// Retarget

/// A user rig matched to a model's joints (rsmt_retarget): immutable, shareable between
/// characters and threads. Owns its handle; move-only; characters keep it alive. Characters
/// created with it (rsmt_character_desc::retarget) take and give rig poses of pose_floats()
/// floats: root position, root rotation, the hips bone's local position, one local rotation
/// per rig bone.
class Retarget {
  public:
    Retarget() noexcept = default;
    static Retarget adopt(rsmt_retarget handle) noexcept { return Retarget(handle); }
    Retarget(Retarget &&other) noexcept : id_(other.id_), info_(other.info_) { other.id_ = 0; }
    Retarget &operator=(Retarget &&other) noexcept {
        if (this != &other) {
            reset();
            id_ = other.id_;
            info_ = other.info_;
            other.id_ = 0;
        }
        return *this;
    }
    Retarget(const Retarget &) = delete;
    Retarget &operator=(const Retarget &) = delete;
    ~Retarget() { reset(); }

    rsmt_retarget id() const noexcept { return id_; }
    explicit operator bool() const noexcept { return id_ != 0; }
    rsmt_retarget release() noexcept {
        const rsmt_retarget h = id_;
        id_ = 0;
        return h;
    }
    void reset() noexcept {
        if (id_ != 0) rsmt_destroy_retarget(id_);
        id_ = 0;
    }
    Ret<void> destroy() {
        const rsmt_retarget h = release();
        RSMT_HPP_CHECK_(rsmt_destroy_retarget(h));
        return detail::ok();
    }

    /// Facts read when the map was made: bone_count, pose_floats, matched_bones, hips_bone, scale,
    /// reference (the one in use).
    const rsmt_retarget_info &info() const noexcept { return info_; }
    uint32_t pose_floats() const noexcept { return id_ == 0 ? 0u : info_.pose_floats; }

    /// The model joint driving rig bone `bone`, or -1 when it keeps its rest pose.
    Ret<int32_t> bone_joint(uint32_t bone) const {
        int32_t j = -1;
        RSMT_HPP_CHECK_(rsmt_get_retarget_bone_joint(id_, bone, &j));
        return j;
    }
    /// A model pose into a rig pose, both in `convention`.
    Ret<void> to_rig(Span<const float> model_pose, Span<float> rig_pose_out,
                     uint32_t convention) const {
        RSMT_HPP_CHECK_(rsmt_retarget_to_rig(id_, convention, model_pose.data(), model_pose.size(),
                                             rig_pose_out.data(), rig_pose_out.size()));
        return detail::ok();
    }
    /// A rig pose into a model pose, both in `convention`.
    Ret<void> from_rig(Span<const float> rig_pose, Span<float> model_pose_out,
                       uint32_t convention) const {
        RSMT_HPP_CHECK_(rsmt_retarget_from_rig(id_, convention, rig_pose.data(), rig_pose.size(),
                                               model_pose_out.data(), model_pose_out.size()));
        return detail::ok();
    }

  private:
    friend class Model;
    explicit Retarget(rsmt_retarget handle) noexcept : id_(handle) {
        std::memset(&info_, 0, sizeof info_);
        info_.struct_size = static_cast<uint32_t>(sizeof info_);
        if (handle != 0 && rsmt_get_retarget_info(handle, &info_) != RSMT_STATUS_OK)
            info_.pose_floats = 0;
    }
    rsmt_retarget id_ = 0;
    rsmt_retarget_info info_{};
};

// ---------------------------------------------------------------------------------------------
// Style

/// An encoded style (rsmt_style): immutable, shareable between characters and threads. Owns its
/// handle; move-only. Characters keep the style alive after this object is destroyed.
class Style {
  public:
    Style() noexcept = default;
    /// Takes ownership of a raw handle (0 gives a null Style).
    static Style adopt(rsmt_style handle) noexcept { return Style(handle); }
    Style(Style &&other) noexcept : id_(other.id_) { other.id_ = 0; }
    Style &operator=(Style &&other) noexcept {
        if (this != &other) {
            reset();
            id_ = other.id_;
            other.id_ = 0;
        }
        return *this;
    }
    Style(const Style &) = delete;
    Style &operator=(const Style &) = delete;
    ~Style() { reset(); }

    rsmt_style id() const noexcept { return id_; }
    explicit operator bool() const noexcept { return id_ != 0; }
    /// Gives up ownership: returns the handle and leaves this object null.
    rsmt_style release() noexcept {
        const rsmt_style h = id_;
        id_ = 0;
        return h;
    }
    /// Destroys the handle now, ignoring errors; the object becomes null.
    void reset() noexcept {
        if (id_ != 0) rsmt_destroy_style(id_);
        id_ = 0;
    }
    /// Destroys the handle now and reports errors (a stale handle after destroy_all, ...). The
    /// object becomes null either way; a null object gives OK.
    Ret<void> destroy() {
        const rsmt_style h = release();
        RSMT_HPP_CHECK_(rsmt_destroy_style(h));
        return detail::ok();
    }

  private:
    explicit Style(rsmt_style handle) noexcept : id_(handle) {}
    rsmt_style id_ = 0;
};

// ---------------------------------------------------------------------------------------------
// Character

/// One animated instance (rsmt_character) with its own state. Owns its handle; move-only. Knows
/// its pose size (pose_floats), taken from the model when it was created.
class Character {
  public:
    Character() noexcept = default;
    /// Takes ownership of a raw handle whose model has `pose_floats` floats per pose.
    static Character adopt(rsmt_character handle, uint32_t pose_floats) noexcept {
        return Character(handle, pose_floats);
    }
    Character(Character &&other) noexcept : id_(other.id_), pose_floats_(other.pose_floats_) {
        other.id_ = 0;
        other.pose_floats_ = 0;
    }
    Character &operator=(Character &&other) noexcept {
        if (this != &other) {
            reset();
            id_ = other.id_;
            pose_floats_ = other.pose_floats_;
            other.id_ = 0;
            other.pose_floats_ = 0;
        }
        return *this;
    }
    Character(const Character &) = delete;
    Character &operator=(const Character &) = delete;
    ~Character() { reset(); }

    rsmt_character id() const noexcept { return id_; }
    explicit operator bool() const noexcept { return id_ != 0; }
    /// Floats per pose (10 + 4*J); 0 for a null Character.
    uint32_t pose_floats() const noexcept { return pose_floats_; }
    /// A zeroed buffer of one pose.
    std::vector<float> make_pose() const { return std::vector<float>(pose_floats_, 0.0f); }

    rsmt_character release() noexcept {
        const rsmt_character h = id_;
        id_ = 0;
        pose_floats_ = 0;
        return h;
    }
    /// Destroys the handle now, ignoring errors; the object becomes null.
    void reset() noexcept {
        if (id_ != 0) rsmt_destroy_character(id_);
        id_ = 0;
        pose_floats_ = 0;
    }
    /// Destroys the handle now and reports errors; the object becomes null either way.
    Ret<void> destroy() {
        const rsmt_character h = release();
        RSMT_HPP_CHECK_(rsmt_destroy_character(h));
        return detail::ok();
    }

    /// Attaches `style` (of this character's model) from the next step on. The character keeps
    /// its own reference.
    Ret<void> set_style(const Style &style) {
        RSMT_HPP_CHECK_(rsmt_set_style(id_, style.id()));
        return detail::ok();
    }

    /// Encodes `clip` into a style the character owns and attaches it.
    Ret<void> set_style_clip(const Clip &clip);

    /// Plans a transition to `target.pose` over `target.seconds` (networks run at the next step).
    Ret<void> set_target(const Target &target) {
        RSMT_HPP_REQUIRE_(target.prev.empty() || target.prev.size() == target.pose.size(),
                          RSMT_STATUS_WRONG_SIZE,
                          "Target::prev must have as many floats as Target::pose");
        rsmt_target_desc desc = target_desc_default();
        desc.flags = target.use_root_velocity ? RSMT_TARGET_USE_ROOT_VELOCITY : 0u;
        desc.pose_floats = static_cast<uint32_t>(target.pose.size());
        desc.seconds = target.seconds;
        desc.target = target.pose.data();
        desc.target_prev = target.prev.empty() ? nullptr : target.prev.data();
        for (size_t i = 0; i < 3; i++) desc.root_velocity[i] = target.root_velocity[i];
        return set_target(desc);
    }

    /// Plans a transition from a raw descriptor (struct_size must be set).
    Ret<void> set_target(const rsmt_target_desc &desc) {
        RSMT_HPP_CHECK_(rsmt_set_target(id_, &desc));
        return detail::ok();
    }

    /// Overrides the initial phase of the next transition (2 * phase_channels floats).
    Ret<void> set_phase(Span<const float> phase) {
        RSMT_HPP_CHECK_(rsmt_set_phase(id_, phase.data(), phase.size()));
        return detail::ok();
    }

    /// Appends an engine-animated pose (pose_floats floats) and ends any transition.
    Ret<void> push_frame(Span<const float> pose) {
        RSMT_HPP_CHECK_(rsmt_push_frame(id_, pose.data(), pose.size()));
        return detail::ok();
    }

    /// Advances one model frame (1 / fps seconds), writes the pose into `pose_out` (exactly
    /// pose_floats floats) and returns the step's RSMT_FLAG_* bits. On error nothing changes.
    Ret<uint32_t> step(Span<float> pose_out) {
        uint32_t flags = 0;
        RSMT_HPP_CHECK_(rsmt_step(id_, pose_out.data(), pose_out.size(), &flags));
        return flags;
    }

    /// Advances by `dt_seconds` of engine time and writes the interpolated pose; returns the
    /// union of the flags of the model steps taken (or the current state when none was due).
    Ret<uint32_t> advance(float dt_seconds, Span<float> pose_out) {
        uint32_t flags = 0;
        RSMT_HPP_CHECK_(rsmt_advance(id_, dt_seconds, pose_out.data(), pose_out.size(), &flags));
        return flags;
    }

    /// The root's motion between the last two emitted poses.
    Ret<RootMotion> root_motion() const {
        RootMotion m;
        RSMT_HPP_CHECK_(rsmt_get_root_motion(id_, m.position.data(), m.rotation.data()));
        return m;
    }

    /// Model frames left until the step flagged RSMT_FLAG_ARRIVED (0 when holding).
    Ret<uint32_t> frames_left() const {
        uint32_t frames = 0;
        RSMT_HPP_CHECK_(rsmt_get_frames_left(id_, &frames));
        return frames;
    }

    /// Writes the current pose (what the last step wrote, or the newest history pose before
    /// any step; not advance()'s interpolation) into `pose_out` (exactly pose_floats floats)
    /// without stepping. On error `pose_out` is unchanged.
    Ret<void> pose(Span<float> pose_out) const {
        RSMT_HPP_CHECK_(rsmt_get_pose(id_, pose_out.data(), pose_out.size()));
        return detail::ok();
    }
    /// The current pose, as pose(Span<float>), in a new buffer.
    Ret<std::vector<float>> pose() const {
        std::vector<float> out = make_pose();
        RSMT_HPP_CHECK_(rsmt_get_pose(id_, out.data(), out.size()));
        return out;
    }

    /// Places the character: moves and turns its whole history rigidly so that its root stands
    /// at `root_position` facing the heading of `root_rotation` (x, y, z, w; only its turn about
    /// the up axis is used), in the character's convention and units. For spawning and
    /// teleporting; refused (RSMT_STATUS_INVALID_ARGUMENT) during a transition or with a target
    /// pending. On error nothing changes.
    Ret<void> place(const std::array<float, 3> &root_position,
                    const std::array<float, 4> &root_rotation) {
        RSMT_HPP_CHECK_(rsmt_place_character(id_, root_position.data(), root_rotation.data()));
        return detail::ok();
    }

    /// The residual of the last arrival since the last set_target, or std::nullopt when the
    /// character has not arrived since then (see Arrival).
    Ret<std::optional<Arrival>> arrival() const {
        rsmt_arrival raw;
        std::memset(&raw, 0, sizeof raw);
        raw.struct_size = static_cast<uint32_t>(sizeof raw);
        RSMT_HPP_CHECK_(rsmt_get_arrival(id_, &raw));
        std::optional<Arrival> out;
        if (raw.arrived != 0) {
            Arrival a;
            a.root_distance = raw.root_distance;
            a.facing_error = raw.facing_error;
            a.max_joint_angle = raw.max_joint_angle;
            a.joint = raw.joint;
            out = a;
        }
        return out;
    }

    /// Does a pending target's re-plan now, on the calling thread (e.g. a worker), so that the
    /// next step costs a steady step; the poses are the ones it would have had without this
    /// call. Nothing to do when no target is pending. On error the target stays pending.
    Ret<void> prepare() {
        RSMT_HPP_CHECK_(rsmt_prepare_target(id_));
        return detail::ok();
    }

    /// The whole state as a versioned blob (rollback, replays, save games).
    Ret<std::vector<uint8_t>> save_state() const {
        size_t needed = 0;
        const Status probe = rsmt_save_state(id_, nullptr, 0, &needed);
        if (probe != RSMT_STATUS_BUFFER_TOO_SMALL) RSMT_HPP_CHECK_(probe);
        std::vector<uint8_t> blob(needed);
        RSMT_HPP_CHECK_(rsmt_save_state(id_, blob.data(), blob.size(), &needed));
        blob.resize(needed);
        return blob;
    }

    /// Restores a blob of save_state (a character of the same model); on error unchanged.
    Ret<void> restore_state(Span<const uint8_t> blob) {
        RSMT_HPP_CHECK_(rsmt_restore_state(id_, blob.data(), blob.size()));
        return detail::ok();
    }

  private:
    friend class Model;
    Character(rsmt_character handle, uint32_t pose_floats) noexcept
        : id_(handle), pose_floats_(pose_floats) {}
    rsmt_character id_ = 0;
    uint32_t pose_floats_ = 0;
};

namespace detail {
inline rsmt_clip_view clip_view(const Clip &clip) noexcept {
    rsmt_clip_view v;
    std::memset(&v, 0, sizeof v);
    v.struct_size = static_cast<uint32_t>(sizeof v);
    v.frames = clip.pose_floats == 0
                   ? 0u
                   : static_cast<uint32_t>(clip.poses.size() / clip.pose_floats);
    v.pose_floats = clip.pose_floats;
    v.fps = clip.fps;
    v.poses = clip.poses.data();
    v.convention = clip.convention;
    v.retarget = clip.retarget;
    return v;
}
inline bool clip_whole(const Clip &clip) noexcept {
    return clip.pose_floats == 0 || clip.poses.size() % clip.pose_floats == 0;
}
} // namespace detail

inline Ret<void> Character::set_style_clip(const Clip &clip) {
    RSMT_HPP_REQUIRE_(detail::clip_whole(clip), RSMT_STATUS_WRONG_SIZE,
                      "Clip::poses is not a whole number of poses of Clip::pose_floats floats");
    const rsmt_clip_view v = detail::clip_view(clip);
    RSMT_HPP_CHECK_(rsmt_set_style_clip(id_, &v));
    return detail::ok();
}

// ---------------------------------------------------------------------------------------------
// Model

/// A loaded bundle (rsmt_model): immutable, shareable between threads. Owns its handle;
/// move-only. Styles and characters made from it keep it alive after this object goes.
class Model {
  public:
    Model() noexcept = default;
    static Model adopt(rsmt_model handle) noexcept { return Model(handle); }
    Model(Model &&other) noexcept : id_(other.id_) { other.id_ = 0; }
    Model &operator=(Model &&other) noexcept {
        if (this != &other) {
            reset();
            id_ = other.id_;
            other.id_ = 0;
        }
        return *this;
    }
    Model(const Model &) = delete;
    Model &operator=(const Model &) = delete;
    ~Model() { reset(); }

    /// Loads a .rsmt file (tens to hundreds of milliseconds: call it off the game thread).
    /// `weights` (RSMT_WEIGHTS_*): how the networks hold their weight matrices; F16 and BF16
    /// halve their memory, and joints drift from F32's by under 1 cm over 40 frames.
    static Ret<Model> load(const char *path, uint32_t weights = RSMT_WEIGHTS_F32) {
        rsmt_model_options o = options(weights);
        rsmt_model h = 0;
        RSMT_HPP_CHECK_(rsmt_load_model_with_options(path, &o, &h));
        return Model(h);
    }
    static Ret<Model> load(const std::string &path, uint32_t weights = RSMT_WEIGHTS_F32) {
        return load(path.c_str(), weights);
    }
    /// Loads a bundle from memory (copied; the bytes may be freed afterwards).
    static Ret<Model> load_from_memory(Span<const uint8_t> bytes,
                                       uint32_t weights = RSMT_WEIGHTS_F32) {
        rsmt_model_options o = options(weights);
        rsmt_model h = 0;
        RSMT_HPP_CHECK_(
            rsmt_load_model_from_memory_with_options(bytes.data(), bytes.size(), &o, &h));
        return Model(h);
    }
    /// The model embedded at build time (RSMT_STATUS_UNSUPPORTED when the build has none).
    static Ret<Model> load_default(uint32_t weights = RSMT_WEIGHTS_F32) {
        rsmt_model_options o = options(weights);
        rsmt_model h = 0;
        RSMT_HPP_CHECK_(rsmt_load_default_model_with_options(&o, &h));
        return Model(h);
    }

    rsmt_model id() const noexcept { return id_; }
    explicit operator bool() const noexcept { return id_ != 0; }
    rsmt_model release() noexcept {
        const rsmt_model h = id_;
        id_ = 0;
        return h;
    }
    /// Destroys the handle now, ignoring errors; the object becomes null.
    void reset() noexcept {
        if (id_ != 0) rsmt_destroy_model(id_);
        id_ = 0;
    }
    /// Destroys the handle now and reports errors; the object becomes null either way.
    Ret<void> destroy() {
        const rsmt_model h = release();
        RSMT_HPP_CHECK_(rsmt_destroy_model(h));
        return detail::ok();
    }

    /// Facts about the model (joint count, pose_floats, fps, duration range, ...).
    Ret<ModelInfo> info() const {
        ModelInfo info;
        std::memset(&info, 0, sizeof info);
        info.struct_size = static_cast<uint32_t>(sizeof info);
        RSMT_HPP_CHECK_(rsmt_get_model_info(id_, &info));
        return info;
    }

    Ret<std::string> name() const { return text(rsmt_get_model_name); }
    Ret<std::string> licence() const { return text(rsmt_get_model_licence); }
    /// Name of joint `index` (bundle order).
    Ret<std::string> joint_name(uint32_t index) const {
        return text(rsmt_get_model_joint_name, index);
    }
    /// Name of built-in style `index`.
    Ret<std::string> style_name(uint32_t index) const {
        return text(rsmt_get_model_style_name, index);
    }
    /// Name of built-in start clip `index`.
    Ret<std::string> start_name(uint32_t index) const {
        return text(rsmt_get_model_start_name, index);
    }
    /// Parent index of every joint (-1 for joint 0).
    Ret<std::vector<int32_t>> joint_parents() const {
        size_t needed = 0;
        const Status probe = rsmt_get_model_joint_parents(id_, nullptr, 0, &needed);
        if (probe != RSMT_STATUS_BUFFER_TOO_SMALL) RSMT_HPP_CHECK_(probe);
        std::vector<int32_t> parents(needed);
        RSMT_HPP_CHECK_(rsmt_get_model_joint_parents(id_, parents.data(), parents.size(), &needed));
        return parents;
    }
    /// Every joint's rest offset from its parent, x y z per joint (3 * joint_count floats,
    /// bundle order), in `convention`'s axes and units (RSMT_CONVENTION_*); offset 0 is the
    /// hips' rest position above the root. With joint_parents(), the model's skeleton.
    Ret<std::vector<float>> joint_offsets(uint32_t convention = RSMT_CONVENTION_NATIVE) const {
        size_t needed = 0;
        const Status probe = rsmt_get_model_joint_offsets(id_, convention, nullptr, 0, &needed);
        if (probe != RSMT_STATUS_BUFFER_TOO_SMALL) RSMT_HPP_CHECK_(probe);
        std::vector<float> offsets(needed);
        RSMT_HPP_CHECK_(
            rsmt_get_model_joint_offsets(id_, convention, offsets.data(), offsets.size(), &needed));
        return offsets;
    }

    /// A new handle to built-in style `name` (unknown names: RSMT_STATUS_INVALID_ARGUMENT, and
    /// the message lists the model's styles).
    Ret<Style> builtin_style(const char *name) const {
        rsmt_style h = 0;
        RSMT_HPP_CHECK_(rsmt_get_builtin_style(id_, name, &h));
        return Style::adopt(h);
    }
    Ret<Style> builtin_style(const std::string &name) const { return builtin_style(name.c_str()); }

    /// Encodes a clip into a new style (about a millisecond for small models).
    Ret<Style> create_style(const Clip &clip) const {
        RSMT_HPP_REQUIRE_(detail::clip_whole(clip), RSMT_STATUS_WRONG_SIZE,
                          "Clip::poses is not a whole number of poses of Clip::pose_floats floats");
        const rsmt_clip_view v = detail::clip_view(clip);
        rsmt_style h = 0;
        RSMT_HPP_CHECK_(rsmt_create_style(id_, &v, &h));
        return Style::adopt(h);
    }

    /// Creates a character from `desc` (start from character_desc_default() and change what
    /// you need; pointers in it are only read during the call). With desc.retarget set, its
    /// poses are rig poses.
    Ret<Character> create_character(const rsmt_character_desc &desc) const {
        ModelInfo info;
        std::memset(&info, 0, sizeof info);
        info.struct_size = static_cast<uint32_t>(sizeof info);
        RSMT_HPP_CHECK_(rsmt_get_model_info(id_, &info));
        rsmt_character h = 0;
        RSMT_HPP_CHECK_(rsmt_create_character(id_, &desc, &h));
        uint32_t pose_floats = info.pose_floats;
        if (desc.retarget != 0) {
            rsmt_retarget_info ri;
            std::memset(&ri, 0, sizeof ri);
            ri.struct_size = static_cast<uint32_t>(sizeof ri);
            if (rsmt_get_retarget_info(desc.retarget, &ri) == RSMT_STATUS_OK)
                pose_floats = ri.pose_floats;
        }
        return Character(h, pose_floats);
    }
    /// A character on a user rig (see Retarget), with this seed and convention.
    Ret<Character> create_character(const Retarget &retarget, uint64_t seed,
                                    uint32_t convention) const {
        rsmt_character_desc desc = character_desc_default();
        desc.seed = seed;
        desc.convention = convention;
        desc.retarget = retarget.id();
        return create_character(desc);
    }

    /// Matches a user rig to this model's joints (microseconds).
    Ret<Retarget> create_retarget(const Rig &rig) const {
        const size_t k = rig.bones.size();
        std::vector<const char *> names(k);
        std::vector<int32_t> parents(k);
        std::vector<float> rot(4 * k), off(3 * k);
        for (size_t i = 0; i < k; i++) {
            const RigBone &b = rig.bones[i];
            names[i] = b.name.c_str();
            parents[i] = b.parent;
            for (size_t c = 0; c < 4; c++) rot[4 * i + c] = b.rest_rotation[c];
            for (size_t c = 0; c < 3; c++) off[3 * i + c] = b.rest_offset[c];
        }
        std::vector<const char *> pairs;
        for (const auto &p : rig.pairs) {
            pairs.push_back(p.first.c_str());
            pairs.push_back(p.second.c_str());
        }
        rsmt_rig_desc d;
        std::memset(&d, 0, sizeof d);
        d.struct_size = static_cast<uint32_t>(sizeof d);
        RSMT_HPP_CHECK_(rsmt_rig_desc_default(&d));
        d.convention = rig.convention;
        d.bone_count = static_cast<uint32_t>(k);
        d.bone_names = k ? names.data() : nullptr;
        d.parents = k ? parents.data() : nullptr;
        d.rest_rotations = k ? rot.data() : nullptr;
        d.rest_offsets = k ? off.data() : nullptr;
        d.pair_count = static_cast<uint32_t>(rig.pairs.size());
        d.pairs = pairs.empty() ? nullptr : pairs.data();
        d.scale = rig.scale;
        d.reference = rig.reference;
        rsmt_retarget h = 0;
        RSMT_HPP_CHECK_(rsmt_create_retarget(id_, &d, &h));
        return Retarget(h);
    }
    /// A character with the defaults, this seed and convention.
    Ret<Character> create_character(uint64_t seed = 0,
                                    uint32_t convention = RSMT_CONVENTION_NATIVE) const {
        rsmt_character_desc desc = character_desc_default();
        desc.seed = seed;
        desc.convention = convention;
        return create_character(desc);
    }

  private:
    explicit Model(rsmt_model handle) noexcept : id_(handle) {}
    /// The defaults with `weights` set (an unknown value is the load's error to report).
    static rsmt_model_options options(uint32_t weights) noexcept {
        rsmt_model_options o;
        std::memset(&o, 0, sizeof o);
        o.struct_size = static_cast<uint32_t>(sizeof o);
        rsmt_model_options_default(&o);
        o.weights = weights;
        return o;
    }

    template <class F, class... A>
    Ret<std::string> text(F f, A... args) const {
        size_t needed = 0;
        const Status probe = f(id_, args..., nullptr, 0, &needed);
        if (probe != RSMT_STATUS_BUFFER_TOO_SMALL) RSMT_HPP_CHECK_(probe);
        std::string s(needed, '\0');
        RSMT_HPP_CHECK_(f(id_, args..., &s[0], s.size(), &needed));
        s.resize(std::strlen(s.c_str()));
        return s;
    }

    rsmt_model id_ = 0;
};

// ---------------------------------------------------------------------------------------------
// Batch stepping

/// The per-character results of a batch call (BatchStepper, BatchJob), in buffers reused from
/// call to call, so a steady-state step allocates nothing once the batch size is stable.
class BatchResults {
  public:
    /// Characters in the last call.
    size_t size() const noexcept { return handles_.size(); }
    /// Character i's pose of the last call (its pose_floats floats).
    Span<const float> pose(size_t i) const noexcept {
        return Span<const float>(poses_.data() + i * n_each_, sizes_[i]);
    }
    /// Character i's RSMT_FLAG_* bits of the last call (0 when it failed).
    uint32_t flags(size_t i) const noexcept { return flags_[i]; }
    /// Character i's status of the last call.
    Status status(size_t i) const noexcept { return status_[i]; }
    /// All poses, frame-major, pose i at i * stride().
    Span<const float> poses() const noexcept {
        return Span<const float>(poses_.data(), poses_.size());
    }
    /// Floats between consecutive poses in poses() (the largest pose_floats).
    size_t stride() const noexcept { return n_each_; }

  protected:
    /// Sizes the buffers for `characters`: flags 0 and statuses OK until the call.
    void prepare(Span<const Character> characters) {
        const size_t count = characters.size();
        size_t n_each = 1;
        handles_.resize(count);
        sizes_.resize(count);
        for (size_t i = 0; i < count; i++) {
            handles_[i] = characters[i].id();
            sizes_[i] = characters[i].pose_floats();
            if (sizes_[i] > n_each) n_each = sizes_[i];
        }
        if (n_each != n_each_ || poses_.size() != count * n_each) {
            n_each_ = n_each;
            poses_.assign(count * n_each, 0.0f);
        }
        flags_.assign(count, 0u);
        status_.assign(count, RSMT_STATUS_OK);
    }

    std::vector<rsmt_character> handles_;
    std::vector<uint32_t> sizes_;
    std::vector<float> poses_;
    std::vector<uint32_t> flags_;
    std::vector<rsmt_status> status_;
    size_t n_each_ = 0;
};

/// Steps many characters one model frame each in one rsmt_step_batch call (characters of one
/// model run the networks together), or advances them by engine time in one
/// rsmt_advance_batch call (ABI 1.5), on the calling thread.
///
/// step() and advance() return normally only when every character stepped. When some failed
/// they throw (or return) an Error with RSMT_STATUS_PARTIAL (or the first failure's status when
/// none stepped); the per-character results (BatchResults) stay readable either way: a failed
/// character's status(i) says why, its flags(i) is 0, its pose is unchanged, and it has not
/// advanced (advance(): not past the model frames it stepped before failing).
class BatchStepper : public BatchResults {
  public:
    BatchStepper() = default;

    /// Steps `characters` (each at most once; null ones fail alone with
    /// RSMT_STATUS_NULL_HANDLE).
    Ret<void> step(Span<const Character> characters) {
        prepare(characters);
        RSMT_HPP_CHECK_(rsmt_step_batch(handles_.data(), handles_.size(), poses_.data(), n_each_,
                                        flags_.data(), status_.data()));
        return detail::ok();
    }

    /// Advances `characters` by `dt_seconds` of engine time, as Character::advance would one by
    /// one: the characters due a model frame step together, and pose(i) is character i's pose
    /// interpolated between its last two model frames (within 1e-5 of its own advance()).
    Ret<void> advance(Span<const Character> characters, float dt_seconds) {
        prepare(characters);
        RSMT_HPP_CHECK_(rsmt_advance_batch(handles_.data(), handles_.size(), dt_seconds,
                                           poses_.data(), n_each_, flags_.data(), status_.data()));
        return detail::ok();
    }
};

/// A batch step or advance that your job system runs in parts on its worker threads (a batch
/// job, rsmt_batch_job, ABI 1.6), with the bits of BatchStepper::step / advance: the library
/// cuts the batch into parts from the batch alone and starts no thread. Owns its handle;
/// move-only. Keep one per batch you step each frame: its tract states and buffers are reused.
///
///   rsmt::BatchJob job = rsmt::BatchJob::create();
///   job.step(characters, [](uint32_t parts, const auto &run) {
///       ParallelFor(int32(parts), [&](int32 i) { run(uint32_t(i)); });   // Unreal
///   });
///   use job.pose(i), job.flags(i), job.status(i) as BatchStepper's.
///
/// Or the three calls yourself: prepare_step() (or prepare_advance()) returns the part count;
/// run_part(i) once for each part, from any threads at once; finish() once all have returned.
/// From prepare to finish the characters are held by the job (busy for every other call).
class BatchJob : public BatchResults {
  public:
    BatchJob() noexcept = default;
    /// A new job (rsmt_create_batch_job).
    static Ret<BatchJob> create() {
        rsmt_batch_job h = 0;
        RSMT_HPP_CHECK_(rsmt_create_batch_job(&h));
        return BatchJob(h);
    }
    BatchJob(BatchJob &&other) noexcept
        : BatchResults(std::move(other)), id_(other.id_), parts_(other.parts_) {
        other.id_ = 0;
        other.parts_ = 0;
    }
    BatchJob &operator=(BatchJob &&other) noexcept {
        if (this != &other) {
            reset();
            BatchResults::operator=(std::move(other));
            id_ = other.id_;
            parts_ = other.parts_;
            other.id_ = 0;
            other.parts_ = 0;
        }
        return *this;
    }
    BatchJob(const BatchJob &) = delete;
    BatchJob &operator=(const BatchJob &) = delete;
    ~BatchJob() { reset(); }

    rsmt_batch_job id() const noexcept { return id_; }
    explicit operator bool() const noexcept { return id_ != 0; }
    /// Destroys the handle now, ignoring errors (a prepared job lets its characters go).
    void reset() noexcept {
        if (id_ != 0) rsmt_destroy_batch_job(id_);
        id_ = 0;
        parts_ = 0;
    }

    /// Locks `characters` and cuts one model frame of each into parts (rsmt_prepare_step_job);
    /// returns the part count. Characters that cannot step fail alone, reported by finish().
    Ret<uint32_t> prepare_step(Span<const Character> characters) {
        prepare(characters);
        RSMT_HPP_CHECK_(
            rsmt_prepare_step_job(id_, handles_.data(), handles_.size(), n_each_, &parts_));
        return parts_;
    }
    /// As prepare_step, for an advance by `dt_seconds` of engine time
    /// (rsmt_prepare_advance_job).
    Ret<uint32_t> prepare_advance(Span<const Character> characters, float dt_seconds) {
        prepare(characters);
        RSMT_HPP_CHECK_(rsmt_prepare_advance_job(id_, handles_.data(), handles_.size(),
                                                 dt_seconds, n_each_, &parts_));
        return parts_;
    }
    /// Parts of the prepared batch.
    uint32_t parts() const noexcept { return parts_; }
    /// Runs part `i` on the calling thread (rsmt_run_job_part): once for each part, from any
    /// threads at once. Never throws (a worker cannot take an exception); a part's failure is
    /// its characters', which finish() reports again.
    Status run_part(uint32_t i) const noexcept { return rsmt_run_job_part(id_, i); }
    /// Ends the batch once every part has run (rsmt_finish_job): the results are readable as
    /// BatchStepper's, and the errors are its step()'s.
    Ret<void> finish() {
        RSMT_HPP_CHECK_(rsmt_finish_job(id_, poses_.data(), flags_.data(), status_.data()));
        return detail::ok();
    }

    /// prepare_step, then `parallel_for(parts, run)`, then finish. `parallel_for` must call
    /// `run(i)` for every i in [0, parts), on any threads, and return when all have returned
    /// (ParallelFor, a thread pool, std::for_each with an execution policy).
    template <class ParallelFor>
    Ret<void> step(Span<const Character> characters, ParallelFor &&parallel_for) {
        prepare(characters);
        RSMT_HPP_CHECK_(
            rsmt_prepare_step_job(id_, handles_.data(), handles_.size(), n_each_, &parts_));
        return run_and_finish(std::forward<ParallelFor>(parallel_for));
    }
    /// As step, for an advance by `dt_seconds` of engine time.
    template <class ParallelFor>
    Ret<void> advance(Span<const Character> characters, float dt_seconds,
                      ParallelFor &&parallel_for) {
        prepare(characters);
        RSMT_HPP_CHECK_(rsmt_prepare_advance_job(id_, handles_.data(), handles_.size(),
                                                 dt_seconds, n_each_, &parts_));
        return run_and_finish(std::forward<ParallelFor>(parallel_for));
    }

  private:
    explicit BatchJob(rsmt_batch_job handle) noexcept : id_(handle) {}

    template <class ParallelFor>
    Ret<void> run_and_finish(ParallelFor &&parallel_for) {
        const rsmt_batch_job id = id_;
        const auto run = [id](uint32_t i) { rsmt_run_job_part(id, i); };
        parallel_for(parts_, run);
        return finish();
    }

    rsmt_batch_job id_ = 0;
    uint32_t parts_ = 0;
};

namespace detail {
/// The characters' raw handles, in order.
inline std::vector<rsmt_character> handles(Span<const Character> characters) {
    std::vector<rsmt_character> out(characters.size());
    for (size_t i = 0; i < characters.size(); i++) out[i] = characters[i].id();
    return out;
}

/// A batch call into caller buffers: `call(handles, count, poses, n_each, flags, statuses)`.
template <class Call>
inline Ret<void> batch_into(Span<const Character> characters, Span<float> poses_out, size_t n_each,
                            Span<uint32_t> flags_out, Span<rsmt_status> status_out, Call call) {
    const size_t count = characters.size();
    RSMT_HPP_REQUIRE_(n_each == 0 || poses_out.size() / n_each >= count, RSMT_STATUS_WRONG_SIZE,
                      "poses_out needs characters.size() * n_each floats");
    RSMT_HPP_REQUIRE_(flags_out.empty() || flags_out.size() >= count, RSMT_STATUS_WRONG_SIZE,
                      "flags_out needs characters.size() entries");
    RSMT_HPP_REQUIRE_(status_out.empty() || status_out.size() >= count, RSMT_STATUS_WRONG_SIZE,
                      "status_out needs characters.size() entries");
    const std::vector<rsmt_character> ids = handles(characters);
    RSMT_HPP_CHECK_(call(ids.data(), count, poses_out.data(), n_each,
                         flags_out.empty() ? nullptr : flags_out.data(),
                         status_out.empty() ? nullptr : status_out.data()));
    return ok();
}
} // namespace detail

/// One-shot batch step into caller buffers: character i's pose goes to
/// poses_out[i * n_each ...], flags_out[i] and status_out[i] get its flags and status
/// (flags_out / status_out may be empty; otherwise they need characters.size() entries).
/// Errors as BatchStepper::step; buffers too small are the wrapper's RSMT_STATUS_WRONG_SIZE.
inline Ret<void> step_batch(Span<const Character> characters, Span<float> poses_out,
                            size_t n_each, Span<uint32_t> flags_out = Span<uint32_t>(),
                            Span<rsmt_status> status_out = Span<rsmt_status>()) {
    return detail::batch_into(characters, poses_out, n_each, flags_out, status_out,
                              [](const rsmt_character *h, size_t count, float *poses, size_t each,
                                 uint32_t *flags, rsmt_status *status) {
                                  return rsmt_step_batch(h, count, poses, each, flags, status);
                              });
}

/// One-shot batch advance by `dt_seconds` of engine time into caller buffers (ABI 1.5): the
/// buffers as step_batch, errors as BatchStepper::advance.
inline Ret<void> advance_batch(Span<const Character> characters, float dt_seconds,
                               Span<float> poses_out, size_t n_each,
                               Span<uint32_t> flags_out = Span<uint32_t>(),
                               Span<rsmt_status> status_out = Span<rsmt_status>()) {
    return detail::batch_into(
        characters, poses_out, n_each, flags_out, status_out,
        [dt_seconds](const rsmt_character *h, size_t count, float *poses, size_t each,
                     uint32_t *flags, rsmt_status *status) {
            return rsmt_advance_batch(h, count, dt_seconds, poses, each, flags, status);
        });
}

/// Character::prepare() for many characters in one rsmt_prepare_batch call (one run of each
/// network per group of characters of one model), e.g. on a worker thread between set_target
/// and the next step. Characters without a pending target are left alone. `status_out` (empty,
/// or characters.size() entries) gets each character's status. When some fail it throws (or
/// returns) RSMT_STATUS_PARTIAL (the first failure's status when none was prepared); a failed
/// character's target stays pending.
inline Ret<void> prepare_batch(Span<const Character> characters,
                               Span<rsmt_status> status_out = Span<rsmt_status>()) {
    const size_t count = characters.size();
    RSMT_HPP_REQUIRE_(status_out.empty() || status_out.size() >= count, RSMT_STATUS_WRONG_SIZE,
                      "status_out needs characters.size() entries");
    const std::vector<rsmt_character> handles = detail::handles(characters);
    RSMT_HPP_CHECK_(rsmt_prepare_batch(handles.data(), count,
                                       status_out.empty() ? nullptr : status_out.data()));
    return detail::ok();
}

} // namespace rsmt

#undef RSMT_HPP_REQUIRE_
#undef RSMT_HPP_CHECK_
#undef RSMT_HPP_FAIL_

#endif // RSMT_HPP
