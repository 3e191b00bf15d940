"""A learner's service for the isolation tests (standard library only, for a bare container on
the host's Python), listening on a Unix socket. It tells what it can reach from inside:
``/connect?port=N`` tries 127.0.0.1:N, ``/read?path=P`` reads a file, ``/write?name=N`` writes one
into its workspace (the working directory)."""

import json
import os
import socket
import sys
import urllib.parse
from http.server import BaseHTTPRequestHandler
from socketserver import ThreadingMixIn, UnixStreamServer


class Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"

    def address_string(self):
        return "unix"

    def log_message(self, *args):
        sys.stderr.write("box-service: " + (args[0] % args[1:]) + "\n")

    def do_GET(self):
        url = urllib.parse.urlsplit(self.path)
        q = dict(urllib.parse.parse_qsl(url.query))
        out = {"path": url.path, "cwd": os.getcwd(), "files": sorted(os.listdir("."))}
        if url.path == "/connect":
            try:
                socket.create_connection(("127.0.0.1", int(q["port"])), timeout=2).close()
                out["connected"] = True
            except OSError as exc:
                out["connected"], out["error"] = False, str(exc)
        elif url.path == "/read":
            try:
                with open(q["path"]) as f:
                    out["text"] = f.read()
            except OSError as exc:
                out["error"] = str(exc)
        elif url.path == "/write":
            with open(q["name"], "w") as f:
                f.write(q.get("text", ""))
            out["files"] = sorted(os.listdir("."))
        body = json.dumps(out).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)


class Server(ThreadingMixIn, UnixStreamServer):
    daemon_threads = True


if __name__ == "__main__":
    Server(sys.argv[1], Handler).serve_forever()
