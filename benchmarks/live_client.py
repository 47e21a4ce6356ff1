"""A minimal Foxglove WebSocket client: subscribe to every channel, keep what arrives.

  client = LiveClient("ws://127.0.0.1:8765")      # a thread connects and reads until the server closes
  client.join(); client.messages                 # [(topic, log time ns, payload bytes), ...]
  client.channels                                # {channel id: the server's advertisement}

For the tests, the benchmark and the README's snapshot; to watch a run, use Foxglove. The
protocol: subprotocol "foxglove.sdk.v1" (the one foxglove-sdk's server accepts), JSON text
operations ("serverInfo", "advertise", ...; this client answers each advertisement with a
"subscribe"), binary Message Data (opcode 1: u32 subscription id, u64 timestamp ns, payload).
Needs the `websockets` package (a dev dependency).

  python -m benchmarks.live_client URL     # prints "connected", then the message count at the end
"""

from __future__ import annotations

import json
import socket
import struct
import sys
import threading
from typing import Any

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


class LiveClient:
    """A viewer on a thread (see the module docstring).

    stall_after: stop reading after that many messages until `resume` is set (the socket's
    receive buffer is then kept small, so the server feels it). send_after: (n, op) sends the
    JSON operation op once n messages have arrived (e.g. a "setParameters").
    """

    def __init__(self, url: str, *, stall_after: int | None = None,
                 send_after: tuple[int, dict[str, Any]] | None = None) -> None:
        self.url, self.stall_after, self.send_after = url, stall_after, send_after
        self.channels: dict[int, dict[str, Any]] = {}
        self.texts: list[dict[str, Any]] = []
        self.messages: list[tuple[str, int, bytes]] = []
        self.resume = threading.Event()
        self.connected = threading.Event()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name="srarm-live-client", daemon=True)
        self.thread.start()

    def _connect(self) -> Any:
        from websockets.sync.client import connect

        host, port = self.url.removeprefix("ws://").rsplit(":", 1)
        host = host.strip("[]")
        sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
        if self.stall_after is not None:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect((host, int(port)))
        # no keepalive pings: a stalled client would miss the pongs and close the connection itself
        return connect(self.url, sock=sock, subprotocols=SUBPROTOCOLS, compression=None, max_size=None,
                       max_queue=4, ping_interval=None)

    def _run(self) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            with self._connect() as ws:
                self.connected.set()
                subscriptions: dict[int, int] = {}   # subscription id -> channel id
                while True:
                    if self.stall_after is not None and len(self.messages) == self.stall_after:
                        self.resume.wait()
                    if self.send_after is not None and len(self.messages) >= self.send_after[0]:
                        ws.send(json.dumps(self.send_after[1]))
                        self.send_after = None
                    try:
                        frame = ws.recv()
                    except ConnectionClosed:
                        return
                    if isinstance(frame, str):
                        self._operation(ws, json.loads(frame), subscriptions)
                    elif frame[0] == 1:  # Message Data
                        sid, stamp = struct.unpack_from("<IQ", frame, 1)
                        self.messages.append((self.channels[subscriptions[sid]]["topic"], stamp, bytes(frame[13:])))
        except BaseException as exc:  # noqa: BLE001 - kept for the caller (join raises it)
            self.error = exc
        finally:
            self.connected.set()

    def _operation(self, ws: Any, op: dict[str, Any], subscriptions: dict[int, int]) -> None:
        self.texts.append(op)
        if op.get("op") != "advertise":
            return
        new = [c for c in op["channels"] if c["id"] not in self.channels]
        subs = []
        for c in new:
            self.channels[c["id"]] = c
            sid = len(subscriptions) + 1
            subscriptions[sid] = c["id"]
            subs.append({"id": sid, "channelId": c["id"]})
        if subs:
            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def join(self, timeout: float = 60.0) -> None:
        """Wait until the server closed the connection; raise what went wrong on the thread."""
        self.thread.join(timeout)
        if self.thread.is_alive():
            raise TimeoutError(f"{self.url}: the server did not close the connection within {timeout:g} s")
        if self.error is not None:
            raise RuntimeError(f"{self.url}: the live client failed: {self.error!r}") from self.error


def main(argv: list[str] | None = None) -> int:
    url = (argv if argv is not None else sys.argv[1:])[0]
    client = LiveClient(url)
    client.connected.wait(30)
    print("connected" if client.error is None else f"failed: {client.error!r}", flush=True)
    client.join(timeout=3600)
    print(len(client.messages), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
