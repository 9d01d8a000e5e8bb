"""A fake OpenAI-compatible server for fast unit tests (http.server on 127.0.0.1 in a thread).

It is not a model: it answers with fixed text. The contract tests run against the real
llama-cpp-python server (``conftest.llama_server``); this fake only checks what the backend sends
and how it reads replies and errors, in milliseconds.
"""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

GOOD_DECISION = '{"adhering":false,"action":"change","instruction":"move to the centerline"}'


PROSE = "The car drifts left; it should move back to the centerline."


def form_of(body: dict[str, Any]) -> str | None:
    """The structured-output form a request uses (None: free text)."""
    if "grammar" in body:
        return "grammar"
    fmt = body.get("response_format") or {}
    if fmt.get("type") == "json_schema":
        return "json_schema"
    if fmt.get("type") == "json_object" and "schema" in fmt:
        return "json_object"
    return None


class FakeOpenAIServer:
    """Serves ``POST /v1/chat/completions``; records every request body and header set.

    Forms in ``refuse`` get HTTP 500 (as llama-cpp-python's server answers ``json_schema``);
    forms in ``ignore`` get prose (a server that drops the field); others get ``reply``.
    """

    def __init__(self, reply: str = GOOD_DECISION, *, stream: bool = True,
                 delay_s: float = 0.0, status: int = 200, usage: bool = True,
                 refuse: frozenset[str] = frozenset(), ignore: frozenset[str] = frozenset()
                 ) -> None:
        self.reply = reply
        self.refuse = refuse
        self.ignore = ignore
        self.stream = stream
        self.delay_s = delay_s
        self.status = status
        self.usage = usage
        self.requests: list[dict[str, Any]] = []
        self.headers: list[dict[str, str]] = []
        self._server = ThreadingHTTPServer(("127.0.0.1", 0), self._handler())
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self._server.server_address[1]}/v1"

    def __enter__(self) -> FakeOpenAIServer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._server.shutdown()
        self._server.server_close()

    def _handler(self) -> type[BaseHTTPRequestHandler]:
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:  # keep test output quiet
                return

            def do_POST(self) -> None:  # noqa: N802 (http.server naming)
                length = int(self.headers.get("Content-Length", 0))
                body = json.loads(self.rfile.read(length))
                outer.requests.append(body)
                outer.headers.append({k.lower(): v for k, v in self.headers.items()})
                if self.path != "/v1/chat/completions":
                    self.send_error(404)
                    return
                form = form_of(body)
                if outer.status != 200 or form in outer.refuse:
                    self.send_response(outer.status if outer.status != 200 else 500)
                    self.send_header("Content-Type", "application/json")
                    self.end_headers()
                    self.wfile.write(b'{"error":{"message":"fake failure"}}')
                    return
                if outer.delay_s:
                    time.sleep(outer.delay_s)
                text = PROSE if form is None or form in outer.ignore else outer.reply
                words = len(" ".join(m["content"] for m in body["messages"]).split())
                usage = {"prompt_tokens": words, "completion_tokens": max(1, len(text) // 4)}
                if outer.stream and body.get("stream"):
                    self._stream(text, usage)
                else:
                    self._json(text, usage)

            def _json(self, text: str, usage: dict[str, int]) -> None:
                payload = {"choices": [{"index": 0, "finish_reason": "stop",
                                        "message": {"role": "assistant", "content": text}}]}
                if outer.usage:
                    payload["usage"] = usage
                raw = json.dumps(payload).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(raw)))
                self.end_headers()
                self.wfile.write(raw)

            def _stream(self, text: str, usage: dict[str, int]) -> None:
                self.send_response(200)
                self.send_header("Content-Type", "text/event-stream")
                self.end_headers()
                pieces = [text[i:i + 5] for i in range(0, len(text), 5)] or [""]
                for index, piece in enumerate(pieces):
                    last = index == len(pieces) - 1
                    chunk = {"choices": [{"index": 0, "delta": {"content": piece},
                                          "finish_reason": "stop" if last else None}]}
                    self.wfile.write(f"data: {json.dumps(chunk)}\n\n".encode())
                if outer.usage:
                    self.wfile.write(f"data: {json.dumps({'choices': [], 'usage': usage})}\n\n"
                                     .encode())
                self.wfile.write(b"data: [DONE]\n\n")
                self.wfile.flush()

        return Handler
