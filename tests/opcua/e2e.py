#!/usr/bin/env python3
"""End-to-end test of the OPC UA server with a client nobody here wrote.

Starts the real `cabletwin` binary on free loopback ports (simulated plant,
sped up) with `--opcua`, and talks to it with the `asyncua` package (PyPI)
as a PLC or an MES would: browse, read, subscribe, call the methods, connect
with a user identity and over an encrypted channel with a client
certificate. Checks against the REST API of the same server that the OPC UA
goals are the REST goals and the refusals carry the REST messages.

    scripts/opcua-e2e.sh [SERVER_BINARY]      (installs asyncua, runs this)

Prints one line per check and `opcua e2e: N passed, N failed`; exits 1 if
any failed. Asserts behaviour, never timing: rates are measured by
scripts/opcua-bench.py and reported in docs/opcua.md.
"""

import argparse
import asyncio
import json
import logging
import math
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import traceback
import urllib.error
import urllib.request
from pathlib import Path

from asyncua import Client, ua
from asyncua.crypto.cert_gen import setup_self_signed_certificate
from asyncua.ua.ua_binary import struct_from_binary
from cryptography.x509.oid import ExtendedKeyUsageOID

NAMESPACE = "urn:cabletwin"
VARIABLES = {
    # name: (variant type, array length or None)
    "Mode": (ua.VariantType.String, None),
    "Time": (ua.VariantType.Double, None),
    "Reflector": (ua.VariantType.Double, 3),
    "ConnectionPoint": (ua.VariantType.Double, 3),
    "Reference": (ua.VariantType.Double, 3),
    "CableForces": (ua.VariantType.Double, 3),
    "Pendulum": (ua.VariantType.Double, 4),
    "Payload": (ua.VariantType.String, None),
    "Degraded": (ua.VariantType.Boolean, None),
    "ActiveGoal": (ua.VariantType.UInt64, None),
}
METHODS = ["MoveTo", "GoalStatus", "Cancel", "Stop", "QuickStop", "Recover"]
# Operation-level AdditionalInfo (OPC UA Part 4, RequestHeader.returnDiagnostics).
DIAG_ADDITIONAL_INFO = 0x80
TOKEN = "opcua-e2e-token"

# asyncua's own log (e.g. the session timeout it was granted) is not ours to print.
logging.getLogger("asyncua").setLevel(logging.ERROR)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """The real binary on free ports; stopped with SIGTERM."""

    def __init__(self, binary, pki, *extra):
        self.http_port, self.opcua_port = free_port(), free_port()
        self.url = f"http://127.0.0.1:{self.http_port}"
        self.opcua = f"opc.tcp://127.0.0.1:{self.opcua_port}/"
        self.log = tempfile.NamedTemporaryFile(prefix="cabletwin-opcua-", suffix=".log", delete=False)
        args = [binary, "serve", "--listen", f"127.0.0.1:{self.http_port}", "--speed", "5", "--no-spin",
                "--opcua", f"127.0.0.1:{self.opcua_port}", "--opcua-pki", str(pki),
                # Two servers at once: each its own journal, in memory.
                "--journal", "none", *extra]
        self.proc = subprocess.Popen(args, stdout=self.log, stderr=subprocess.STDOUT)
        # The first start makes the certificate (an RSA key: seconds).
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited {self.proc.returncode}: {Path(self.log.name).read_text()}")
            if "OPC UA on" in Path(self.log.name).read_text():
                return
            time.sleep(0.1)
        self.stop()
        raise RuntimeError("server did not start its OPC UA endpoint within 120 s")

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def rest(self, method, path, body=None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path, data=data, method=method)
        req.add_header("Content-Type", "application/json")
        if self.token:
            req.add_header("Authorization", "Bearer " + self.token)
        try:
            with urllib.request.urlopen(req, timeout=30) as r:
                return r.status, json.loads(r.read() or b"null")
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read())

    token = None


async def cell_of(client):
    ns = await client.get_namespace_index(NAMESPACE)
    return ns, await client.nodes.objects.get_child(f"{ns}:Cell")


async def call_raw(client, obj, method, args):
    """A Call request asking for the operation's diagnostics; the result
    and its diagnostic's AdditionalInfo (None when there is none)."""
    req = ua.CallRequest()
    req.RequestHeader.ReturnDiagnostics = DIAG_ADDITIONAL_INFO
    m = ua.CallMethodRequest()
    m.ObjectId, m.MethodId, m.InputArguments = obj, method, args
    req.Parameters.MethodsToCall = [m]
    resp = struct_from_binary(ua.CallResponse, await client.uaclient.protocol.send_request(req))
    resp.ResponseHeader.ServiceResult.check()
    diag = (resp.DiagnosticInfos or [None])[0]
    return resp.Results[0], (diag.AdditionalInfo if diag else None)


def target_variant(xyz):
    return ua.Variant(list(xyz), ua.VariantType.Double)


def move_args(target, duration=0.0, action=""):
    return [target_variant(target), ua.Variant(float(duration), ua.VariantType.Double),
            ua.Variant(action, ua.VariantType.String)]


async def method_id(cell, ns, name):
    return (await cell.get_child(f"{ns}:{name}")).nodeid


async def wait_goal(cell, ns, goal_id, timeout=120.0):
    deadline = time.monotonic() + timeout
    while True:
        status, reason, final_error = await cell.call_method(
            f"{ns}:GoalStatus", ua.Variant(goal_id, ua.VariantType.UInt64))
        if status in ("succeeded", "aborted", "canceled"):
            return status, reason, final_error
        if time.monotonic() > deadline:
            raise AssertionError(f"goal {goal_id} still {status} after {timeout} s")
        await asyncio.sleep(0.05)


def home_of(server):
    _, cfg = server.rest("GET", "/api/config")
    return [cfg["start"][0], cfg["start"][1], cfg["start"][2] - cfg["l"]]


# --- the checks; each takes the servers it needs ---------------------------


async def browse(open_server, _):
    async with Client(open_server.opcua) as c:
        assert NAMESPACE in await c.get_namespace_array()
        ns, cell = await cell_of(c)
        kids = {}
        for node in await cell.get_children():
            kids[(await node.read_browse_name()).Name] = await node.read_node_class()
        for v in VARIABLES:
            assert kids.get(v) == ua.NodeClass.Variable, f"{v}: {kids.get(v)}"
        for m in METHODS:
            assert kids.get(m) == ua.NodeClass.Method, f"{m}: {kids.get(m)}"
        mv = await cell.get_child(f"{ns}:MoveTo")
        inputs = await (await mv.get_child("0:InputArguments")).read_value()
        assert [a.Name for a in inputs] == ["Target", "Duration", "Action"], inputs
        assert inputs[0].ValueRank == 1 and list(inputs[0].ArrayDimensions) == [3]
        outputs = await (await mv.get_child("0:OutputArguments")).read_value()
        assert [a.Name for a in outputs] == ["GoalId"]
        endpoints = await c.get_endpoints()
        got = sorted((e.SecurityPolicyUri.rsplit("#", 1)[-1], e.SecurityMode.name) for e in endpoints)
        assert got == [("Basic256Sha256", "Sign"), ("Basic256Sha256", "SignAndEncrypt"),
                       ("None", "None_")], got


async def read_every_variable(open_server, _):
    async with Client(open_server.opcua) as c:
        ns, cell = await cell_of(c)
        for name, (vtype, length) in VARIABLES.items():
            node = await cell.get_child(f"{ns}:{name}")
            dv = await node.read_data_value()
            assert dv.StatusCode.is_good(), f"{name}: {dv.StatusCode}"
            assert dv.Value.VariantType == vtype, f"{name}: {dv.Value.VariantType}"
            assert await node.read_data_type_as_variant_type() == vtype, name
            if length is None:
                assert not dv.Value.is_array, name
            else:
                assert len(dv.Value.Value) == length, f"{name}: {dv.Value.Value}"
                assert await node.read_value_rank() == 1, name
                assert list(await node.read_array_dimensions()) == [length], name
                assert all(math.isfinite(x) for x in dv.Value.Value), f"{name}: {dv.Value.Value}"
        _, state = open_server.rest("GET", "/api/state")
        mode = await (await cell.get_child(f"{ns}:Mode")).read_value()
        assert mode == state["mode"] == "holding", (mode, state["mode"])
        assert await (await cell.get_child(f"{ns}:ActiveGoal")).read_value() == 0
        assert await (await cell.get_child(f"{ns}:Payload")).read_value() == ""
        reflector = await (await cell.get_child(f"{ns}:Reflector")).read_value()
        assert max(abs(a - b) for a, b in zip(reflector, state["reflector"])) < 1e-3, (reflector, state)
        t1 = await (await cell.get_child(f"{ns}:Time")).read_value()
        await asyncio.sleep(0.3)
        t2 = await (await cell.get_child(f"{ns}:Time")).read_value()
        assert t2 > t1, f"Time does not advance: {t1} then {t2}"


class Counter:
    def __init__(self):
        self.values = []

    def datachange_notification(self, node, val, data):
        self.values.append(val)


async def move_and_subscribe(open_server, _):
    """MoveTo followed to `succeeded` while Reflector is subscribed; the goal
    is the REST goal."""
    home = home_of(open_server)
    target = [home[0] + 0.08, home[1] - 0.04, home[2] + 0.03]
    async with Client(open_server.opcua) as c:
        ns, cell = await cell_of(c)
        counter = Counter()
        sub = await c.create_subscription(50, counter)
        await sub.subscribe_data_change(await cell.get_child(f"{ns}:Reflector"), queuesize=10,
                                        sampling_interval=0)
        await asyncio.sleep(0.2)
        before = len(counter.values)
        goal = await cell.call_method(f"{ns}:MoveTo", *move_args(target, 4.0))
        assert isinstance(goal, int) and goal > 0, goal
        active = await (await cell.get_child(f"{ns}:ActiveGoal")).read_value()
        status, reason, final_error = await wait_goal(cell, ns, goal)
        assert status == "succeeded", (status, reason)
        assert reason == ""
        assert 0 <= final_error < 1e-3, final_error
        await asyncio.sleep(0.3)
        during = counter.values[before:]
        await sub.delete()
        # A 4 s move at 5x is 0.8 s of wall time, 16 updates at 20 Hz: a
        # bound no slow machine misses, and values that moved to the target.
        assert len(during) >= 3, f"{len(during)} Reflector notifications during the move"
        assert len({tuple(v) for v in during}) >= 3, during
        assert max(abs(a - b) for a, b in zip(during[-1], target)) < 1e-3, (during[-1], target)
        print(f"      {len(during)} Reflector notifications during the move; ActiveGoal {active}")
    code, goals = open_server.rest("GET", "/api/goals")
    mine = [g for g in goals if g["id"] == goal]
    assert code == 200 and len(mine) == 1, goals
    assert mine[0]["status"] == "succeeded"
    assert max(abs(a - b) for a, b in zip(mine[0]["target"], target)) < 1e-12, mine[0]
    assert mine[0]["waypoints"] == [{"target": target, "duration": 4.0}], mine[0]["waypoints"]
    # The call is in the audit as its REST twin (POST /api/goals) records
    # it: the operation's status (201) and summary (the goal's id and its
    # status when it was queued: queued, or active when it started at once).
    code, audit = open_server.rest("GET", "/api/audit?limit=1000")
    calls = [a for a in audit if a["method"] == "OPCUA" and a["summary"] in (f"goal {goal} queued", f"goal {goal} active")]
    assert code == 200 and len(calls) == 1, audit
    assert calls[0]["path"] == "opc.tcp Cell.MoveTo" and calls[0]["status"] == 201, calls


async def outside_the_workspace(open_server, _):
    """Refused with BadInvalidArgument and the API's own message; nothing queued."""
    far = [5.0, 0.0, 0.5]
    async with Client(open_server.opcua) as c:
        ns, cell = await cell_of(c)
        _, before = open_server.rest("GET", "/api/goals")
        result, message = await call_raw(c, cell.nodeid, await method_id(cell, ns, "MoveTo"), move_args(far))
        assert result.StatusCode.value == ua.StatusCodes.BadInvalidArgument, result.StatusCode
        code, body = open_server.rest("POST", "/api/goals", {"waypoints": [{"target": far}]})
        assert code == 422, (code, body)
        assert message == body["message"], (message, body)
        assert "workspace" in message, message
        _, after = open_server.rest("GET", "/api/goals")
        assert len(after) == len(before), "a refused goal was queued"
        print(f"      {message}")


async def bad_arguments(open_server, _):
    """NaN, wrong lengths and types, unknown actions: BadInvalidArgument
    naming the argument, nothing queued."""
    home = home_of(open_server)
    cases = [
        ("NaN", move_args([home[0], math.nan, home[2]]), 0, "NaN"),
        ("infinite duration", move_args(home, math.inf), 1, "Duration"),
        ("negative duration", move_args(home, -1.0), 1, "Duration"),
        ("two coordinates", [target_variant(home[:2])] + move_args(home)[1:], 0, "got 2"),
        ("a scalar target", [ua.Variant(1.0, ua.VariantType.Double)] + move_args(home)[1:], 0, "Target"),
        ("unknown action", move_args(home, 0.0, "drop"), 2, "drop"),
    ]
    async with Client(open_server.opcua) as c:
        ns, cell = await cell_of(c)
        mid = await method_id(cell, ns, "MoveTo")
        _, before = open_server.rest("GET", "/api/goals")
        for what, args, bad, text in cases:
            result, message = await call_raw(c, cell.nodeid, mid, args)
            assert result.StatusCode.value == ua.StatusCodes.BadInvalidArgument, (what, result.StatusCode)
            assert message and text in message, (what, message)
            per_arg = [s.value for s in result.InputArgumentResults]
            assert per_arg[bad] == ua.StatusCodes.BadInvalidArgument, (what, per_arg)
            assert sum(1 for s in per_arg if s == 0) == 2, (what, per_arg)
        result, message = await call_raw(c, cell.nodeid, mid, move_args(home)[:1])
        assert result.StatusCode.value == ua.StatusCodes.BadArgumentsMissing, result.StatusCode
        result, message = await call_raw(c, cell.nodeid, await method_id(cell, ns, "GoalStatus"),
                                         [ua.Variant(999999, ua.VariantType.UInt64)])
        assert result.StatusCode.value == ua.StatusCodes.BadNotFound, result.StatusCode
        assert message == "no goal with id 999999", message
        _, after = open_server.rest("GET", "/api/goals")
        assert len(after) == len(before), "a refused goal was queued"


async def cancel_stop_recover(open_server, _):
    home = home_of(open_server)
    async with Client(open_server.opcua) as c:
        ns, cell = await cell_of(c)
        slow = await cell.call_method(f"{ns}:MoveTo", *move_args([home[0] + 0.05, home[1], home[2]], 30.0))
        queued = await cell.call_method(f"{ns}:MoveTo", *move_args(home, 30.0))
        await cell.call_method(f"{ns}:Cancel", ua.Variant(queued, ua.VariantType.UInt64))
        status, reason, _ = await wait_goal(cell, ns, queued)
        assert status == "canceled", (status, reason)
        await cell.call_method(f"{ns}:Stop")
        status, _, _ = await wait_goal(cell, ns, slow)
        assert status == "canceled", status
        # Canceling a finished goal: the REST 409, here BadInvalidState.
        result, message = await call_raw(c, cell.nodeid, await method_id(cell, ns, "Cancel"),
                                         [ua.Variant(slow, ua.VariantType.UInt64)])
        assert result.StatusCode.value == ua.StatusCodes.BadInvalidState, result.StatusCode
        assert "already canceled" in message, message
        # Not in fault: Recover has nothing to do and says Good.
        await cell.call_method(f"{ns}:Recover")
        code, g = open_server.rest("GET", f"/api/goals/{queued}")
        assert code == 200 and g["status"] == "canceled", g
        # Back home for the next checks.
        back = await cell.call_method(f"{ns}:MoveTo", *move_args(home))
        assert (await wait_goal(cell, ns, back))[0] == "succeeded"


async def anonymous_refused_with_token(_, token_server):
    home = home_of(token_server)
    async with Client(token_server.opcua) as c:
        ns, cell = await cell_of(c)
        # Reading is open.
        assert await (await cell.get_child(f"{ns}:Mode")).read_value() in ("holding", "moving")
        mv = await cell.get_child(f"{ns}:MoveTo")
        assert (await mv.read_attribute(ua.AttributeIds.UserExecutable)).Value.Value is False
        gs = await cell.get_child(f"{ns}:GoalStatus")
        assert (await gs.read_attribute(ua.AttributeIds.UserExecutable)).Value.Value is True
        _, before = token_server.rest("GET", "/api/goals")
        for name, args in [("MoveTo", move_args(home)), ("Stop", []), ("Recover", []),
                           ("Cancel", [ua.Variant(1, ua.VariantType.UInt64)])]:
            result, _ = await call_raw(c, cell.nodeid, await method_id(cell, ns, name), args)
            assert result.StatusCode.value == ua.StatusCodes.BadUserAccessDenied, (name, result.StatusCode)
        _, after = token_server.rest("GET", "/api/goals")
        assert len(after) == len(before), "an anonymous call queued a goal"


async def operator_with_token(_, token_server):
    home = home_of(token_server)
    c = Client(token_server.opcua)
    c.set_user("operator")
    c.set_password(TOKEN)
    async with c:
        ns, cell = await cell_of(c)
        goal = await cell.call_method(f"{ns}:MoveTo", *move_args([home[0], home[1] + 0.02, home[2]]))
        assert (await wait_goal(cell, ns, goal))[0] == "succeeded"
    code, g = token_server.rest("GET", f"/api/goals/{goal}")
    assert code == 200 and g["status"] == "succeeded", g
    # The operator's call is in the audit, with the role.
    code, audit = token_server.rest("GET", "/api/audit?limit=1000")
    calls = [a for a in audit if a["method"] == "OPCUA" and a["summary"] in (f"goal {goal} queued", f"goal {goal} active")]
    assert code == 200 and len(calls) == 1 and calls[0]["role"] == "operator", audit
    wrong = Client(token_server.opcua)
    wrong.set_user("operator")
    wrong.set_password(TOKEN + "x")
    try:
        async with wrong:
            raise AssertionError("a wrong password was accepted")
    except ua.UaStatusCodeError as e:
        assert e.code == ua.StatusCodes.BadUserAccessDenied, e


async def encrypted_with_a_trusted_client_certificate(_, token_server):
    """Basic256Sha256 SignAndEncrypt: an unknown client certificate is
    refused and kept in pki/rejected/; moved to pki/trusted/ it is accepted
    (docs/opcua.md, "Trusting a client")."""
    pki = token_server.pki
    work = Path(tempfile.mkdtemp(prefix="opcua-client-"))
    key, cert = work / "client-key.pem", work / "client-cert.der"
    uri = "urn:cabletwin:e2e-client"
    await setup_self_signed_certificate(key, cert, uri, socket.gethostname(),
                                        [ExtendedKeyUsageOID.CLIENT_AUTH], {"commonName": "cabletwin-e2e"})

    async def connect():
        c = Client(token_server.opcua)
        c.application_uri = uri
        await c.set_security_string(f"Basic256Sha256,SignAndEncrypt,{cert},{key}")
        c.set_user("operator")
        c.set_password(TOKEN)
        async with c:
            ns, cell = await cell_of(c)
            return await (await cell.get_child(f"{ns}:Mode")).read_value()

    try:
        await connect()
        raise AssertionError("an untrusted client certificate was accepted")
    except ua.UaStatusCodeError as e:
        assert e.code == ua.StatusCodes.BadCertificateUntrusted, e
    rejected = list((pki / "rejected").glob("*.der"))
    assert len(rejected) == 1, rejected
    rejected[0].rename(pki / "trusted" / rejected[0].name)
    assert await connect() in ("holding", "moving")
    shutil.rmtree(work, ignore_errors=True)


def start_failures(binary, pki):
    """A busy OPC UA address, and a non-loopback one without --token, stop
    the start with a message naming --opcua and a non-zero exit."""
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        runs = [
            ([f"127.0.0.1:{port}"], "cannot listen"),
            (["0.0.0.0:0"], "not a loopback address"),
            (["127.0.0.1:not-a-port"], "--opcua"),
        ]
        for addr, text in runs:
            r = subprocess.run([binary, "serve", "--listen", "127.0.0.1:0", "--no-spin", "--opcua-pki", str(pki),
                                "--opcua", *addr], capture_output=True, text=True, timeout=60)
            assert r.returncode != 0, (addr, r.returncode)
            assert "--opcua" in r.stderr and text in r.stderr, (addr, r.stderr)


async def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", required=True)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="cabletwin-opcua-e2e-"))
    pki = work / "pki"
    passed, failed = 0, 0

    def report(name, error=None):
        nonlocal passed, failed
        if error is None:
            passed += 1
            print(f"ok    {name}")
        else:
            failed += 1
            print(f"FAIL  {name}: {error}")

    servers = []
    try:
        # One PKI folder for both servers: the certificate is made once.
        open_server = Server(args.bin, pki)
        servers.append(open_server)
        token_server = Server(args.bin, pki, "--token", TOKEN)
        token_server.token, token_server.pki = TOKEN, pki
        servers.append(token_server)
        checks = [browse, read_every_variable, move_and_subscribe, outside_the_workspace, bad_arguments,
                  cancel_stop_recover, anonymous_refused_with_token, operator_with_token,
                  encrypted_with_a_trusted_client_certificate]
        for check in checks:
            try:
                await asyncio.wait_for(check(open_server, token_server), timeout=180)
                report(check.__name__)
            except Exception as e:  # noqa: BLE001 - every failure is reported
                report(check.__name__, f"{type(e).__name__}: {e}")
                traceback.print_exc()
        try:
            start_failures(args.bin, pki)
            report("start_failures")
        except Exception as e:  # noqa: BLE001
            report("start_failures", f"{type(e).__name__}: {e}")
    finally:
        for s in servers:
            s.stop()
        if failed:
            for s in servers:
                print(f"--- server log {s.log.name}")
                print(Path(s.log.name).read_text()[-4000:])
        shutil.rmtree(work, ignore_errors=True)
    print(f"opcua e2e: {passed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(asyncio.run(main()))
