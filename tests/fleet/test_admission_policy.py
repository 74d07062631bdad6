"""The admission policy on its own, fed real signed frames at given arrival times: how often a sender is
challenged, when it is refused and challenged afresh, and what is counted."""

from __future__ import annotations

import os

from fleet.mavlink import admission
from fleet.mavlink.admission import Admission, ChallengePolicy
from fleet.mavlink.codec import MavCodec, mavlink2
from fleet.mavlink.signing import enable_signing
from fleet.mavlink.timesync import Timesync
from fleet.state import DroneId

KEY = os.urandom(32)
POLICY = ChallengePolicy(attempts=3, timeout_s=0.25, refused_for_s=60.0)


class Drone:
    """A keyed drone's codec and what the station's parser makes of its frames."""

    def __init__(self, port: int = 14600, sysid: int = 1) -> None:
        self.id = DroneId("127.0.0.1", port, sysid)
        self.codec = MavCodec(sysid, 1)
        enable_signing(self.codec.mav, KEY)
        self.station = MavCodec(255, 190)
        enable_signing(self.station.mav, KEY, sign_outgoing=False)

    def received(self, frame: bytes) -> mavlink2.MAVLink_message:
        (message,) = self.station.parse_datagram(frame)
        return message

    def heartbeat(self) -> mavlink2.MAVLink_message:
        return self.received(self.codec.encode(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)))

    def answer(self, request: Timesync) -> mavlink2.MAVLink_message:
        return self.received(request.answer(123_456_789, 255, 190).encode(self.codec))


def admission_recording_challenges(policy: ChallengePolicy = POLICY) -> tuple[Admission, list[tuple[DroneId, Timesync]]]:
    sent: list[tuple[DroneId, Timesync]] = []
    return Admission(lambda drone_id, request: sent.append((drone_id, request)), policy), sent


def test_a_sender_is_challenged_at_most_attempts_times_then_refused_and_challenged_afresh_after_refused_for_s():
    gate, sent = admission_recording_challenges()
    drone = Drone()
    t_s = 0.0
    assert gate.offer(drone.id, drone.heartbeat(), t_s) == [] and len(sent) == 1
    assert gate.offer(drone.id, drone.heartbeat(), t_s + 0.1) == [] and len(sent) == 1  # within timeout_s: no re-send
    for attempt in range(2, POLICY.attempts + 1):
        t_s += POLICY.timeout_s
        gate.offer(drone.id, drone.heartbeat(), t_s)
        assert len(sent) == attempt
    assert len({request.ts1_ns for _, request in sent}) == 1  # re-sent with the same number
    assert gate.unproven == POLICY.attempts + 1  # all held
    t_s += POLICY.timeout_s
    gate.offer(drone.id, drone.heartbeat(), t_s)  # one more unanswered round: refused
    gate.offer(drone.id, drone.answer(sent[0][1]), t_s + 1.0)  # too late: refused frames are not looked at
    assert len(sent) == POLICY.attempts and drone.id not in gate.admitted
    assert gate.unproven == POLICY.attempts + 3
    # after refused_for_s it is challenged afresh, with a new number, and admitted by the answer to it
    t_s += POLICY.refused_for_s
    assert gate.offer(drone.id, drone.heartbeat(), t_s) == [] and len(sent) == POLICY.attempts + 1
    fresh = sent[-1][1]
    assert fresh.ts1_ns != sent[0][1].ts1_ns
    assert gate.offer(drone.id, drone.answer(sent[0][1]), t_s + 0.01) == []  # the old number proves nothing now
    held = gate.offer(drone.id, drone.answer(fresh), t_s + 0.02)
    assert [(m.get_type(), at_s) for m, at_s in held] == [("HEARTBEAT", t_s), ("TIMESYNC", t_s + 0.01)]
    assert drone.id in gate.admitted and gate.unproven == POLICY.attempts + 3
    heartbeat = drone.heartbeat()
    assert gate.offer(drone.id, heartbeat, t_s + 1.0) == [(heartbeat, t_s + 1.0)]


def test_the_challenge_is_addressed_to_the_sender_and_a_request_from_it_does_not_admit_it():
    gate, sent = admission_recording_challenges()
    drone = Drone(sysid=7)
    gate.offer(drone.id, drone.heartbeat(), 0.0)
    ((to, request),) = sent
    assert to == drone.id and request.is_request and (request.target_system, request.target_component) == (7, 1)
    echoed_request = drone.received(Timesync(0, request.ts1_ns, 255, 190).encode(drone.codec))  # tc1 = 0: not an answer
    assert gate.offer(drone.id, echoed_request, 0.1) == [] and drone.id not in gate.admitted


def test_beyond_max_pending_senders_the_oldest_challenge_is_dropped_and_counted(monkeypatch):
    monkeypatch.setattr(admission, "MAX_PENDING", 2)
    gate, sent = admission_recording_challenges()
    drones = [Drone(port=14600 + k) for k in range(3)]
    for drone in drones:
        gate.offer(drone.id, drone.heartbeat(), 0.0)
    assert gate.unproven == 3 and len(sent) == 3
    assert gate.offer(drones[0].id, drones[0].answer(sent[0][1]), 0.1) == []  # its challenge was dropped ...
    assert len(sent) == 4 and sent[-1][0] == drones[0].id  # ... so it gets a fresh one, which drops drone 1's
    assert gate.unproven == 4  # two evicted heartbeats, drone 2's held one, drone 0's answer held
    assert [m.get_type() for m, _ in gate.offer(drones[2].id, drones[2].answer(sent[2][1]), 0.2)] == ["HEARTBEAT"]
    assert drones[2].id in gate.admitted and gate.unproven == 3
