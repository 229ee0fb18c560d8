"""A Foxglove WebSocket client for the live-view tests, in a process of its own.

    python tests/live_client.py PORT SECONDS [--topics /a,/b] [--read-delay S] [--old-name]

Connects the way Foxglove does (``Sec-WebSocket-Protocol`` offering ``foxglove.websocket.v1``
and ``foxglove.sdk.v1``, the name foxglove-sdk's server answers to; the protocol is the same),
subscribes to every advertised channel (or ``--topics``), reads for SECONDS and prints a JSON
line: the negotiated subprotocol and the messages and bytes received per topic. With
``--read-delay`` it sleeps that long after every message: a client too slow for the stream.
With ``--old-name`` it offers only ``foxglove.websocket.v1``, as older Foxglove clients do.
"""

from __future__ import annotations

import argparse
import json
import struct
import time

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
MESSAGE_DATA = 0x01


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("port", type=int)
    parser.add_argument("seconds", type=float)
    parser.add_argument("--topics", default="")
    parser.add_argument("--read-delay", type=float, default=0.0)
    parser.add_argument("--old-name", action="store_true")
    args = parser.parse_args()
    wanted = set(filter(None, args.topics.split(",")))
    topic_of: dict[int, str] = {}
    counts: dict[str, int] = {}
    sizes: dict[str, int] = {}
    next_id = 1
    deadline = time.monotonic() + args.seconds
    offered = SUBPROTOCOLS[:1] if args.old_name else SUBPROTOCOLS
    with connect(f"ws://127.0.0.1:{args.port}", subprotocols=offered, max_size=None) as ws:  # type: ignore[arg-type]
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = ws.recv(timeout=min(left, 0.5))
            except TimeoutError:
                continue
            except ConnectionClosed:  # the server stopped (the recording's command ended)
                break
            if isinstance(frame, str):
                message = json.loads(frame)
                if message.get("op") != "advertise":
                    continue
                subscriptions = []
                for channel in message["channels"]:
                    if not wanted or channel["topic"] in wanted:
                        topic_of[next_id] = channel["topic"]
                        subscriptions.append({"id": next_id, "channelId": channel["id"]})
                        next_id += 1
                if subscriptions:
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
            elif frame[0] == MESSAGE_DATA:
                (subscription,) = struct.unpack_from("<I", frame, 1)
                topic = topic_of.get(subscription, "?")
                counts[topic] = counts.get(topic, 0) + 1
                sizes[topic] = sizes.get(topic, 0) + len(frame) - 13
                if args.read_delay:
                    time.sleep(args.read_delay)
        protocol = ws.subprotocol
    print(json.dumps({"subprotocol": protocol, "messages": counts, "bytes": sizes}))


if __name__ == "__main__":
    main()
