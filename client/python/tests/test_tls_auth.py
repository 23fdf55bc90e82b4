"""TLS and bearer tokens: certificates made now with openssl, tokens in a file."""

import os

import grpc
import pytest

import stereo_vo
from conftest import Server, make_pki

ALICE = "alice-pytest-token-0123456789"
BOB = "bob-pytest-token-0123456789"


@pytest.fixture(scope="module")
def secure(tmp_path_factory):
    folder = str(tmp_path_factory.mktemp("pki"))
    pki = make_pki(folder)
    tokens = os.path.join(folder, "tokens.txt")
    with open(tokens, "w") as f:
        f.write(f"# principal token\nalice {ALICE}\nbob {BOB}\n")
    server = Server(os.path.join(folder, "server"), [
        "--tls_cert=" + pki["server"], "--tls_key=" + pki["server_key"],
        "--auth_tokens_file=" + tokens])
    yield server, pki
    server.stop()
    log = server.log()
    assert ALICE not in log and BOB not in log  # tokens never reach the log


def test_tls_and_token_track_a_session(secure, sequence):
    server, pki = secure
    with stereo_vo.Client(server.address, token=ALICE, tls_ca=pki["ca"]) as alice:
        session = alice.create_session(sequence.calibration, label="alice")
        poses = list(alice.track(session, sequence.frames(0, 5)))
        assert [p.frame_index for p in poses] == list(range(5))
        assert all(p.ok for p in poses) and 2.0 < poses[-1].position[2] < 5.0
        assert [s.session_id for s in alice.list_sessions()] == [session.id]
        with alice.watch(session, from_frame=0) as watch:
            first = next(watch)
        assert first.frame_index == 0 and first.replayed

        # Bob has his own sessions and cannot follow alice's.
        with stereo_vo.Client(server.address, token=BOB, tls_ca=pki["ca"]) as bob:
            assert bob.list_sessions() == []
            with pytest.raises(stereo_vo.UnauthenticatedError) as e:
                bob.trajectory(session)
            assert e.value.code == grpc.StatusCode.PERMISSION_DENIED
        alice.close_session(session)


def test_a_missing_or_wrong_token_is_unauthenticated(secure, sequence):
    server, pki = secure
    for token in (None, "not-a-configured-token"):
        with stereo_vo.Client(server.address, token=token, tls_ca=pki["ca"]) as c:
            with pytest.raises(stereo_vo.UnauthenticatedError) as e:
                c.create_session(sequence.calibration)
            assert e.value.code == grpc.StatusCode.UNAUTHENTICATED


def test_plaintext_or_the_wrong_ca_cannot_connect(secure, sequence):
    server, pki = secure
    for kwargs in ({}, {"tls_ca": pki["other_ca"]}):
        with stereo_vo.Client(server.address, token=ALICE, timeout_s=5, **kwargs) as c:
            with pytest.raises(stereo_vo.UnavailableError):
                c.list_sessions()
