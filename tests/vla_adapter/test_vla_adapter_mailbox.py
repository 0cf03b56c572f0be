"""Mailbox: no torn reads under a concurrent 100 Hz writer, staleness, generation bumps."""

import threading
import time

import numpy as np
import pytest

from tacwire import StateFrame
from vla_adapter.mailbox import MailboxConfig, StateMailbox

N = 64


def _frame(seq, gen=0):
    # every field is a function of seq, so a read mixing two frames is detectable
    return StateFrame.from_float(seq, 10_000 * seq, gen, np.full(N, seq % 2000, np.float64))


def test_empty_then_valid_then_stale():
    mb = StateMailbox(MailboxConfig(staleness_limit_s=0.05))
    assert mb.read().reason == "empty" and not mb.read().valid
    mb.publish(_frame(3), host_rx_time_s=100.0)
    r = mb.read(now_s=100.01)
    assert r.valid and r.seq == 3 and r.device_time_us == 30_000 and r.host_rx_time_s == 100.0
    assert np.all(r.state == 3)
    r = mb.read(now_s=100.2)
    assert not r.valid and r.reason == "stale" and r.age_s == pytest.approx(0.2)


def test_generation_bump_never_serves_pre_reset_state():
    mb = StateMailbox()
    mb.publish(_frame(1))
    g = mb.bump_generation()
    r = mb.read()
    assert not r.valid and r.state is None and r.mailbox_generation == g


def test_late_publish_from_before_bump_is_rejected():
    # writer built its snapshot under the old generation, the bump landed, then the store happened
    mb = StateMailbox()
    mb.publish(_frame(1))
    old = mb._snap
    mb.bump_generation()
    mb._snap = old  # the interleaving a concurrent reset can produce
    r = mb.read()
    assert not r.valid and r.reason == "reset" and r.state is None


def test_reset_rejects_in_flight_frames_of_old_encoder_generation():
    mb = StateMailbox()
    mb.publish(_frame(1, gen=4))
    mb.bump_generation(reject_encoder_generation=4)
    assert not mb.publish(_frame(2, gen=4))
    assert mb.read().reason == "empty"
    assert mb.publish(_frame(0, gen=5))
    r = mb.read()
    assert r.valid and r.encoder_generation == 5
    assert mb.publish(_frame(1, gen=4))  # after the device moved on, the filter is released


def test_config_validation_names_parameter():
    with pytest.raises(ValueError, match="staleness_limit_s"):
        MailboxConfig(staleness_limit_s=0)


def test_no_torn_reads_under_concurrent_100hz_writer():
    mb = StateMailbox(MailboxConfig(staleness_limit_s=1.0))
    stop = threading.Event()
    rx_of_seq = {}
    n_frames = 150      # a fixed count at a ~100 Hz pace, so the test does not depend on machine load

    def writer():
        next_t = time.perf_counter()
        for seq in range(n_frames):
            rx = time.monotonic()
            rx_of_seq[seq] = rx
            mb.publish(_frame(seq), host_rx_time_s=rx)
            if (seq + 1) % 50 == 0:
                mb.bump_generation()  # resets mixed in: a read must never mix generations
            next_t += 0.01
            time.sleep(max(0.0, next_t - time.perf_counter()))
        stop.set()

    bad = []
    reads = [0]

    def reader():
        while not stop.is_set():
            r = mb.read()
            reads[0] += 1
            time.sleep(0.0002)  # readers far faster than 1 Hz, but not a pure GIL spin
            if r.state is None:
                continue
            s = r.seq
            if not (np.all(r.state == s % 2000) and r.device_time_us == 10_000 * s
                    and r.host_rx_time_s == rx_of_seq.get(s)):
                bad.append(s)

    threads = [threading.Thread(target=writer)] + [threading.Thread(target=reader) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(rx_of_seq) == n_frames
    assert reads[0] > 100
    assert bad == []
    # The writer takes no lock, so it cannot wait on readers (see StateMailbox.publish); how long a
    # publish takes is measured in the consumer's timing log and benchmarks/closed_loop_latency.py,
    # not asserted here, where it would only measure this machine's load.
