#!/usr/bin/python3
"""Loopback TCP forwarder for scripts/soak.sh that drops connections.

Listens on 127.0.0.1 (ephemeral port, written atomically to --port_file) and
forwards every connection to 127.0.0.1:--target_port. From time to time it
severs one open connection on both sides at once, the way a dropped link ends
a client's gRPC connection; the client's built-in reconnect then resumes its
session (the server replays the frames it already had). New connections keep
working.

The disconnect schedule is fixed by --seed: the gaps between disconnects are
exponential with mean --mean_interval_s and the victim is the n-th open
connection in accept order, n drawn from the same generator. Which stream a
connection belongs to still depends on timing.

On SIGTERM it writes a one-line summary to stdout (accepted, severed) and exits.
Standard library only: run with /usr/bin/python3.
"""

import argparse
import os
import random
import selectors
import signal
import socket
import sys
import threading
import time


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--target_port", type=int, required=True)
    parser.add_argument("--port_file", required=True)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--mean_interval_s", type=float, default=5.0,
                        help="mean time between two disconnects; 0 = never")
    return parser.parse_args()


class Proxy:
    def __init__(self, target_port):
        self.target_port = target_port
        self.lock = threading.Lock()
        self.pairs = []  # [client socket, server socket], accept order
        self.accepted = 0
        self.severed = 0
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(64)
        self.port = self.listener.getsockname()[1]

    def accept_loop(self):
        while True:
            try:
                client, _ = self.listener.accept()
            except OSError:
                return
            try:
                upstream = socket.create_connection(("127.0.0.1", self.target_port))
            except OSError:
                client.close()
                continue
            for s in (client, upstream):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            pair = [client, upstream]
            with self.lock:
                self.pairs.append(pair)
                self.accepted += 1
            threading.Thread(target=self.pump, args=(pair,), daemon=True).start()

    def pump(self, pair):
        """Copies bytes both ways until either side closes or the pair is severed."""
        sel = selectors.DefaultSelector()
        peer = {pair[0]: pair[1], pair[1]: pair[0]}
        for s in pair:
            sel.register(s, selectors.EVENT_READ)
        try:
            while True:
                for key, _ in sel.select():
                    data = key.fileobj.recv(1 << 16)
                    if not data:
                        return
                    peer[key.fileobj].sendall(data)
        except (OSError, ValueError):
            return
        finally:
            sel.close()
            self.close_pair(pair)

    def close_pair(self, pair):
        with self.lock:
            if pair in self.pairs:
                self.pairs.remove(pair)
        for s in pair:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()

    def sever_one(self, rng):
        with self.lock:
            if not self.pairs:
                return
            pair = self.pairs[rng.randrange(len(self.pairs))]
            self.severed += 1
        self.close_pair(pair)


def main():
    args = parse_args()
    proxy = Proxy(args.target_port)
    threading.Thread(target=proxy.accept_loop, daemon=True).start()
    tmp = args.port_file + ".tmp"
    with open(tmp, "w") as f:
        f.write(f"{proxy.port}\n")
    os.replace(tmp, args.port_file)

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    rng = random.Random(args.seed)
    while not stop.is_set():
        if args.mean_interval_s <= 0:
            stop.wait(1.0)
            continue
        if stop.wait(rng.expovariate(1.0 / args.mean_interval_s)):
            break
        proxy.sever_one(rng)
    with proxy.lock:
        print(f"proxy: accepted={proxy.accepted} severed={proxy.severed}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
