"""Serving a backend over HTTP, as ``vlmsearch vlm serve`` does: an OpenAI-compatible server.

`server` (the FastAPI app, its responses, fault hooks and `ServerThread`), `request_body`
(validating a chat-completions request body and rebuilding the `VLMRequest`, pure) and
`provider_sim` (the latency and rate limit that make the server behave like a hosted
provider). The server answers with any backend, the embedded VLM by default.
"""
