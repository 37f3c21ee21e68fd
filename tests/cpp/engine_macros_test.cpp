// rsmt.hpp and the Unreal plugin's RsmtRigMath.h included after the macros Unreal and
// <windows.h> define (engine_macros.h), as a plugin source file sees them after CoreMinimal.h or
// <windows.h>. Compiling is most of the test; the run steps a few characters through both
// headers. Prints "N passed, M failed".
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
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
#if defined(__cpp_lib_span)
#include <span>
#endif

#include "check.h"

#include "engine_macros.h"

#include "RsmtRigMath.h"
#include "rsmt.hpp"

// The macros are still in force here.
static_assert(max(1, 2) == 2 && min(1, 2) == 1, "windows.h min/max");
static_assert(INDEX_NONE == -1 && TRUE == 1 && ERROR == 0, "engine constants");

namespace {

#if defined(RSMT_NO_EXCEPTIONS)
template <class T>
T take(rsmt::Result<T> &&r) {
    if (!r) {
        std::printf("FAILED: %s\n", r.error().message().c_str());
        std::exit(1);
    }
    return std::move(r).value();
}
#else
template <class T>
T take(T &&v) {
    return std::move(v);
}
#endif

} // namespace

int main(int argc, char **argv) {
    const char *path = argc > 1 ? argv[1] : "tests/fixtures/tiny.rsmt";
    CHECK(rsmt::abi_compatible());
    rsmt::Model model = take(rsmt::Model::load(path));
    const std::vector<int32_t> parents = take(model.joint_parents());
    rsmt::Rig rig;
    rig.convention = RSMT_CONVENTION_UNREAL;
    for (size_t j = 0; j < parents.size(); j++) {
        rsmt::RigBone b;
        b.name = take(model.joint_name(static_cast<uint32_t>(j)));
        b.parent = parents[j];
        b.rest_offset = {{0.0f, 0.0f, j == 0 ? 95.0f : 12.0f}};
        rig.bones.push_back(b);
    }
    rsmt::Retarget rt = take(model.create_retarget(rig));
    rsmt::Character a = take(model.create_character(rt, 1, RSMT_CONVENTION_UNREAL));
    rsmt::Character b = take(model.create_character(rt, 2, RSMT_CONVENTION_UNREAL));
    rsmt::ue::CharacterSet set;
    set.add(a);
    set.add(b);
    CHECK(set.advance(0.1f).empty());
    std::vector<float> pose;
    CHECK(set.latest(a.id(), pose) && pose.size() == rt.pose_floats());
    CHECK(set.sample(b.id(), pose) && pose.size() == rt.pose_floats());
    // Result<T>::value(), whose helper was once named check().
    rsmt::Result<int> r(7);
    CHECK(r.value() == 7 && *r == 7);
    check(test::passed > 0);
    verify(test::failed == 0);
    std::printf("%d passed, %d failed\n", test::passed, test::failed);
    return test::failed == 0 ? 0 : 1;
}
