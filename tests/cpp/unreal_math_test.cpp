// The engine-free half of the Unreal plugin (samples/unreal/Rsmt/Source/Rsmt/Public/RsmtRigMath.h)
// against the real librsmt (argv[1]: tests/fixtures/tiny.rsmt): quaternion helpers in Unreal's
// axes, the root frame, and a CharacterSet of retargeted characters advanced in batches by an
// uneven engine clock against the same characters advanced one by one, and advance_parallel
// (a batch job's parts on std::threads) against advance, bit for bit. Prints "N passed, M
// failed".
#include "RsmtRigMath.h"
#include "check.h"
#include "pool.h"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <vector>

namespace {

using test::failed;
using test::passed;

bool near(float a, float b, float tol) { return std::fabs(a - b) <= tol; }

void test_math() {
    using namespace rsmt::ue;
    const Vec3 left = rotate(yaw(static_cast<float>(M_PI) / 2), {1, 0, 0});
    CHECK(near(left.x, 0, 1e-6f) && near(left.y, 1, 1e-6f)); // +90° about +Z: front to +Y
    CHECK(near(yaw_angle(mul(yaw(0.5f), yaw(-1.2f))), -0.7f, 1e-5f));
    const std::vector<int32_t> order = parent_first_order({2, -1, 1, 0});
    CHECK(order.size() == 4 && order[0] == 1 && order[1] == 2 && order[2] == 0 && order[3] == 3);
    CHECK(parent_first_order({1, 0}).empty());
    const RootFrame f = RootFrame::align({500, 100, 0}, yaw(1.0f), {30, 10, 0}, yaw(0.2f));
    const Vec3 at = f.to_engine(Vec3{30, 10, 0});
    CHECK(near(at.x, 500, 1e-3f) && near(at.y, 100, 1e-3f) && near(at.z, 0, 1e-3f));
    CHECK(near(yaw_angle(f.to_engine(yaw(0.2f))), 1.0f, 1e-5f));
    const Vec3 back = f.from_engine(f.to_engine(Vec3{1, 2, 3}));
    CHECK(near(back.x, 1, 1e-3f) && near(back.y, 2, 1e-3f) && near(back.z, 3, 1e-3f));
}

void test_character_set(const char *path) {
    rsmt::Model model = rsmt::Model::load(path);
    rsmt::Rig rig;
    rig.convention = RSMT_CONVENTION_UNREAL;
    const std::vector<int32_t> parents = model.joint_parents();
    rsmt::RigBone root;
    root.name = "root";
    rig.bones.push_back(root);
    for (size_t j = 0; j < parents.size(); j++) {
        rsmt::RigBone b;
        b.name = model.joint_name(static_cast<uint32_t>(j));
        b.parent = parents[j] + 1;
        b.rest_offset = {{0.0f, 0.0f, j == 0 ? 95.0f : 12.0f}};
        rig.bones.push_back(b);
    }
    rsmt::Retarget rt = model.create_retarget(rig);
    std::vector<rsmt::Character> batched, single;
    rsmt::ue::CharacterSet set;
    for (uint64_t i = 0; i < 3; i++) {
        batched.push_back(model.create_character(rt, i, RSMT_CONVENTION_UNREAL));
        single.push_back(model.create_character(rt, i, RSMT_CONVENTION_UNREAL));
        set.add(batched.back());
    }
    CHECK(set.size() == 3);
    std::vector<float> pose, a, b(rt.pose_floats()), prev;
    CHECK(!set.latest(batched[0].id(), pose) && !set.sample(batched[0].id(), pose));
    CHECK(set.advance(1.0f / 60).empty());
    for (size_t i = 0; i < 3; i++) {
        single[i].advance(1.0f / 60, b);
        CHECK(set.latest(batched[i].id(), pose));
        pose[0] += 100.0f * static_cast<float>(i + 1); // forward, cm
        rsmt::Target t;
        t.pose = pose;
        t.seconds = 2.0f;
        batched[i].set_target(t);
        single[i].set_target(t);
    }
    const float dts[] = {1.0f / 60, 1.0f / 144, 0.05f, 1.0f / 30};
    float worst = 0;
    for (int f = 0; f < 40; f++) {
        const float dt = dts[f % 4];
        CHECK(set.advance(dt).empty());
        for (size_t i = 0; i < 3; i++) {
            single[i].advance(dt, b);
            CHECK(set.sample(batched[i].id(), a));
            for (size_t k = 0; k < a.size(); k++) worst = std::max(worst, std::fabs(a[k] - b[k]));
        }
    }
    CHECK(worst < 1e-2f); // cm
    set.sample(batched[0].id(), prev);
    CHECK(set.advance(NAN).empty());
    set.sample(batched[0].id(), a);
    CHECK(a == prev); // a NaN dt advances nothing
    // a destroyed member fails alone; the others advance
    const rsmt_character gone = batched[2].id();
    batched[2].reset();
    const std::vector<rsmt_character> failed_now = set.advance(0.1f);
    CHECK(failed_now.size() == 1 && failed_now[0] == gone);
    set.sample(batched[0].id(), a);
    CHECK(a[0] != prev[0]);
    set.remove(gone);
    CHECK(set.size() == 2);
}

// CharacterSet::advance_parallel (a batch job's parts through a parallel-for, as the subsystem
// runs them through ParallelFor) against advance: 72 characters, the same bits every frame.
void test_character_set_parallel(const char *path) {
    rsmt::Model model = rsmt::Model::load(path);
    std::vector<rsmt::Character> a, b;
    rsmt::ue::CharacterSet serial, parallel;
    for (uint64_t i = 0; i < 72; i++) {
        a.push_back(model.create_character(100 + i, RSMT_CONVENTION_UNREAL));
        b.push_back(model.create_character(100 + i, RSMT_CONVENTION_UNREAL));
        serial.add(a.back());
        parallel.add(b.back());
    }
    uint32_t most = 0;
    const auto pool = [&most](uint32_t parts, const auto &run) {
        most = std::max(most, parts);
        test::parallel_for(parts, run);
    };
    const float dts[] = {1.0f / 30, 1.0f / 60, 0.05f, 1.0f / 144};
    std::vector<float> pa, pb;
    bool same = true;
    for (int f = 0; f < 12; f++) {
        if (f == 1)
            for (size_t i = 0; i < 72; i++) {
                if (i % 9 == 8 || !serial.latest(a[i].id(), pa)) continue;
                pa[0] += 100.0f + static_cast<float>(i); // forward, cm
                rsmt::Target t;
                t.pose = pa;
                t.seconds = 1.2f;
                a[i].set_target(t);
                b[i].set_target(t);
            }
        const float dt = dts[f % 4];
        CHECK(serial.advance(dt).empty());
        CHECK(parallel.advance_parallel(dt, pool).empty());
        for (size_t i = 0; i < 72; i++) {
            same = same && serial.sample(a[i].id(), pa) && parallel.sample(b[i].id(), pb) &&
                   std::memcmp(pa.data(), pb.data(), pa.size() * sizeof(float)) == 0;
        }
    }
    CHECK(same && most >= 2);
}

} // namespace

int main(int argc, char **argv) {
    const char *path = argc > 1 ? argv[1] : "tests/fixtures/tiny.rsmt";
    try {
        test_math();
        test_character_set(path);
        test_character_set_parallel(path);
    } catch (const rsmt::Error &e) {
        std::printf("FAILED: unexpected rsmt::Error %u: %s\n", static_cast<unsigned>(e.status()), e.what());
        failed++;
    }
    std::printf("%d passed, %d failed\n", passed, failed);
    return failed == 0 ? 0 : 1;
}
