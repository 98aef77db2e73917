"""A real chat-completions server on loopback with scripted replies, for the agentic tests.

It speaks the protocol the ``openai`` package expects (POST /v1/chat/completions, JSON body,
the OpenAI response schema with ``usage`` and ``finish_reason``) and serves, per role
(coder or judge, told apart by the system prompt), the next scripted action: an answer, an
HTTP error (with or without Retry-After), a delay (client timeout), a connection reset.
"""

from __future__ import annotations

import json
import socket
import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

Action = dict[str, Any]


def answer(
    content: str,
    finish_reason: str = "stop",
    prompt_tokens: int = 100,
    completion_tokens: int = 20,
    **extra: Any,
) -> Action:
    return {
        "content": content,
        "finish_reason": finish_reason,
        "usage": (prompt_tokens, completion_tokens),
    } | extra


def verdict(ok: bool, critique: str = "fine", **extra: Any) -> Action:
    return answer(json.dumps({"verdict": ok, "critique": critique}), **extra)


def role_of(body: dict[str, Any]) -> str:
    system = next((m.get("content", "") for m in body.get("messages", []) if m.get("role") == "system"), "")
    return "judge" if system.startswith("You review") else "coder"


class ChatServer:
    """``with ChatServer() as s: s.script('coder', [...]); ... s.url``; ``s.requests`` logs every request."""

    def __init__(self, default: Callable[[str, dict[str, Any]], Action] | None = None) -> None:
        self.queues: dict[str, deque[Action]] = {"coder": deque(), "judge": deque()}
        self.default = default
        self.requests: list[dict[str, Any]] = []
        self.lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args: Any) -> None:  # quiet
                pass

            def do_POST(self) -> None:  # noqa: N802
                length = int(self.headers.get("Content-Length", 0))
                body = json.loads(self.rfile.read(length) or b"{}")
                role = role_of(body)
                with server.lock:
                    server.requests.append(
                        {
                            "role": role,
                            "path": self.path,
                            "body": body,
                            "authorization": self.headers.get("Authorization"),
                        }
                    )
                    queue = server.queues[role]
                    action = queue.popleft() if queue else None
                if action is None:
                    if server.default is None:
                        self._send(500, {"error": {"message": f"no scripted reply left for the {role}"}})
                        return
                    action = server.default(role, body)
                if action.get("sleep"):
                    time.sleep(action["sleep"])
                if action.get("reset"):
                    self.connection.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                    self.connection.close()
                    self.close_connection = True
                    return
                if "status" in action:
                    self._send(
                        action["status"],
                        action.get("body", {"error": {"message": "scripted error"}}),
                        action.get("headers", {}),
                    )
                    return
                prompt, completion = action.get("usage", (10, 10))
                self._send(
                    200,
                    {
                        "id": f"chatcmpl-{len(server.requests)}",
                        "object": "chat.completion",
                        "created": 0,
                        "model": body.get("model", "m"),
                        "choices": [
                            {
                                "index": 0,
                                "finish_reason": action.get("finish_reason", "stop"),
                                "message": {"role": "assistant", "content": action.get("content")},
                            }
                        ],
                        "usage": {
                            "prompt_tokens": prompt,
                            "completion_tokens": completion,
                            "total_tokens": prompt + completion,
                        },
                    },
                )

            def _send(
                self, status: int, payload: dict[str, Any], headers: dict[str, str] | None = None
            ) -> None:
                data = json.dumps(payload).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                for k, v in (headers or {}).items():
                    self.send_header(k, v)
                self.end_headers()
                self.wfile.write(data)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.httpd.handle_error = lambda request, address: None  # a client that timed out went away
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def script(self, role: str, actions: list[Action]) -> None:
        with self.lock:
            self.queues[role].extend(actions)

    def count(self, role: str | None = None) -> int:
        with self.lock:
            return sum(1 for r in self.requests if role is None or r["role"] == role)

    def __enter__(self) -> ChatServer:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
