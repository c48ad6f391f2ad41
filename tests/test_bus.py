"""The motion stream over a real zenoh bus on loopback: sequencing, credits, the acked end."""
from __future__ import annotations

import threading
import time

import pytest

from protocol.bus import Node, StreamBroken, StreamReceiver, StreamSender, decode_json_stream
from protocol.config import parse_machine
from protocol.messages import Block, JobStart, StreamEnd

CFG = parse_machine()


def _pair(endpoint):
    producer = Node("interpreter", CFG, endpoint, listen=True).__enter__()
    consumer = Node("planner", CFG, endpoint).__enter__()
    return producer, consumer


def test_stream_delivers_every_item_once_in_order_under_credit(endpoint):
    producer, consumer = _pair(endpoint)
    window, n = 8, 3000
    try:
        tx = StreamSender(producer, "blocks", window)
        rx = StreamReceiver(consumer, "blocks", window,
                            decode_json_stream(JobStart, Block, StreamEnd))
        producer.announce()
        consumer.announce()
        producer.wait_alive(["planner"], 10)
        seen, backlog, failures = [], [], []

        def consume():
            while True:
                item = rx.next(timeout=10)
                if item is None:  # said to the test's own thread (an assert here fails
                    failures.append(f"nothing within 10 s after {len(seen)} items")
                    return  # nothing)
                backlog.append(rx.q.qsize())
                if isinstance(item, StreamEnd):
                    rx.ack_end(item, {"items": len(seen)})
                    return
                seen.append(item.seq)
                if item.seq % 500 == 0:
                    time.sleep(0.05)  # a slow consumer: the producer must wait for credit
                rx.done(item)

        t = threading.Thread(target=consume)
        t.start()
        t0 = time.monotonic()
        tx.begin(JobStart(7, 0, "p", "snap", 0.0, [0, 0, 0]), handshake_s=0.1)
        handshake = time.monotonic() - t0
        for i in range(n):
            tx.send_message(Block(7, 0, "feed", i, [float(i), 0, 0], 1.0, start=[0, 0, 0]))
        ack = tx.finish()
        t.join(10)
        assert not t.is_alive() and failures == []
        assert ack == {"items": n + 1}
        assert seen == list(range(n + 1))  # item 0 is the JobStart
        assert max(backlog) <= window  # never more in flight than the credit allows
        # each item counted once; what was dropped as a duplicate can only be the
        # handshake's repeats (one each 0.1 s until the first credit)
        assert rx.received == n + 2
        assert rx.duplicates <= handshake / 0.1 + 1
    finally:
        consumer.__exit__()
        producer.__exit__()


def test_sender_fails_cleanly_when_the_consumer_vanishes(endpoint):
    producer, consumer = _pair(endpoint)
    try:
        tx = StreamSender(producer, "blocks", 4)
        rx = StreamReceiver(consumer, "blocks", 4, decode_json_stream(JobStart, Block, StreamEnd))
        producer.announce()
        consumer.announce()
        producer.wait_alive(["planner"], 10)
        threading.Thread(target=lambda: rx.done(rx.next(timeout=10))).start()
        tx.begin(JobStart(1, 0, "p", "snap", 0.0, [0, 0, 0]))
        consumer.__exit__()  # the consumer is gone; nobody credits the rest
        t0 = time.monotonic()
        with pytest.raises(StreamBroken, match="planner is gone"):
            for i in range(100):
                tx.send_message(Block(1, 0, "feed", i, [0, 0, 0], 1.0, start=[0, 0, 0]))
        assert time.monotonic() - t0 < 5
    finally:
        producer.__exit__()
