"""Batch jobs (ABI 1.6) through the binding: BatchJob's parts on a thread pool give the bits of
step_batch / advance_batch, workers= on those does too, and the misuse errors."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import rsmt


def crowd(model, count, seed0):
    """``count`` characters (every seventh holding), the rest with a target 1 m ahead."""
    chars = []
    for i in range(count):
        c = model.character(seed=seed0 + i, convention="unity" if i % 2 else "native")
        if i % 7 != 6:
            t = c.pose()
            t[2] += 1.0 + 0.01 * i
            c.set_target(t, 0.6 + 0.02 * (i % 20))
        chars.append(c)
    return chars


def bits(a):
    return np.ascontiguousarray(a).view(np.uint32)


def test_job_parts_on_a_thread_pool_give_the_serial_bits(model):
    serial, jobbed = crowd(model, 80, 300), crowd(model, 80, 300)
    most = 0
    with rsmt.BatchJob() as job, ThreadPoolExecutor(4) as pool:
        for frame in range(10):
            if frame % 2 == 0:
                want = rsmt.step_batch(serial)
                got = job.step(jobbed, executor=pool)
            else:
                dt = 1 / 30 if frame % 4 == 1 else 0.05
                want = rsmt.advance_batch(serial, dt)
                got = job.advance(jobbed, dt, executor=pool)
            most = max(most, job.parts or 0)
            assert np.array_equal(bits(got[0]), bits(want[0])), f"frame {frame}"
            assert np.array_equal(got[1], want[1])
        # workers= on the module functions runs a job on a pool of its own.
        want = rsmt.step_batch(serial)
        got = rsmt.step_batch(jobbed, workers=3)
        assert np.array_equal(bits(got[0]), bits(want[0]))
        want = rsmt.advance_batch(serial, 0.05)
        got = rsmt.advance_batch(jobbed, 0.05, workers=2)
        assert np.array_equal(bits(got[0]), bits(want[0]))


def test_job_parts_run_by_hand_and_misuse(model):
    serial, jobbed = crowd(model, 80, 500), crowd(model, 80, 500)
    with rsmt.BatchJob() as job:
        parts = job.prepare_step(jobbed)
        assert parts == job.parts >= 2
        assert job.run_part(parts) == rsmt.STATUS["INVALID_ARGUMENT"]
        for i in reversed(range(1, parts)):
            assert job.run_part(i) == 0
        with pytest.raises(rsmt.RsmtError) as e:
            job.finish()  # part 0 has not run
        assert e.value.name == "INVALID_ARGUMENT"
        with pytest.raises(rsmt.RsmtError) as e:
            jobbed[0].step()  # held by the prepared job
        assert e.value.name == "BUSY"
        assert job.run_part(0) == 0
        assert job.run_part(0) == rsmt.STATUS["INVALID_ARGUMENT"]  # twice
        got = job.finish()
        want = rsmt.step_batch(serial)
        assert np.array_equal(bits(got[0]), bits(want[0]))
        with pytest.raises(rsmt.RsmtError) as e:
            job.finish()  # not prepared
        assert e.value.name == "INVALID_ARGUMENT"
        # A failed character is reported as step_batch reports it.
        jobbed[1].close()
        with pytest.raises(rsmt.RsmtError) as e:
            job.step([jobbed[0], jobbed[2]] * 2, workers=2)
        assert e.value.name == "PARTIAL"
        assert list(e.value.statuses) == [0, 0, rsmt.STATUS["INVALID_ARGUMENT"], rsmt.STATUS["INVALID_ARGUMENT"]]
        job.prepare_step(jobbed[2:5])
    # Closed while prepared: its characters are free again.
    jobbed[2].step()
