"""A small HTTP + WebSocket echo service for the IDE gateway tests (standard library only, so it
runs in a bare container on the host's Python). HTTP answers with what it received; the
WebSocket at any path echoes each message back, text as text and binary as binary."""

import base64
import hashlib
import json
import struct
import sys
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

GUID = b"258EAFA5-E914-47DA-95CA-C5AB0DC85B11"


class Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"

    def log_message(self, *args):
        sys.stderr.write("echo-service: " + (args[0] % args[1:]) + "\n")

    def _reply(self, status, body, headers=()):
        data = body.encode()
        self.send_response(status)
        for k, v in headers:
            self.send_header(k, v)
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)

    def do_GET(self):
        if self.headers.get("Upgrade", "").lower() == "websocket":
            return self._websocket()
        if self.path.startswith("/redirect"):
            return self._reply(302, "", [("Location", "/landed")])
        if self.path.startswith("/set-cookie"):
            return self._reply(200, "ok", [("Set-Cookie", "rd_session=evil; Path=/"),
                                           ("Set-Cookie", "svc=1; Path=/")])
        self._reply(200, json.dumps({"service": NAME, "method": "GET", "path": self.path,
                                     "headers": dict(self.headers)}), [("Content-Type", "application/json")])

    def do_POST(self):
        body = self.rfile.read(int(self.headers.get("Content-Length", 0) or 0)).decode()
        self._reply(200, json.dumps({"service": NAME, "method": "POST", "path": self.path, "body": body}),
                    [("Content-Type", "application/json")])

    def _websocket(self):
        accept = base64.b64encode(hashlib.sha1(self.headers["Sec-WebSocket-Key"].encode() + GUID).digest())
        self.send_response(101)
        self.send_header("Upgrade", "websocket")
        self.send_header("Connection", "Upgrade")
        self.send_header("Sec-WebSocket-Accept", accept.decode())
        offered = [p.strip() for p in self.headers.get("Sec-WebSocket-Protocol", "").split(",") if p.strip()]
        if offered:
            self.send_header("Sec-WebSocket-Protocol", offered[0])
        self.end_headers()
        self.wfile.flush()
        while True:
            head = self.rfile.read(2)
            if len(head) < 2:
                return
            opcode, length = head[0] & 0x0F, head[1] & 0x7F
            if length == 126:
                length = struct.unpack(">H", self.rfile.read(2))[0]
            elif length == 127:
                length = struct.unpack(">Q", self.rfile.read(8))[0]
            mask = self.rfile.read(4) if head[1] & 0x80 else b"\0\0\0\0"
            payload = bytes(b ^ mask[i % 4] for i, b in enumerate(self.rfile.read(length)))
            if opcode == 8:  # close: answer and end
                self._frame(8, payload[:2])
                return
            if opcode == 9:  # ping
                self._frame(10, payload)
            elif opcode in (1, 2):
                self._frame(opcode, payload)

    def _frame(self, opcode, payload):
        n = len(payload)
        head = bytes([0x80 | opcode]) + (bytes([n]) if n < 126 else
                                          bytes([126]) + struct.pack(">H", n) if n < 65536 else
                                          bytes([127]) + struct.pack(">Q", n))
        self.wfile.write(head + payload)
        self.wfile.flush()


if __name__ == "__main__":
    NAME = sys.argv[2] if len(sys.argv) > 2 else "echo"
    ThreadingHTTPServer(("127.0.0.1", int(sys.argv[1])), Handler).serve_forever()
