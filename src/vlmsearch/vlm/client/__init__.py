"""Talking to a remote model: the transport of the OpenAI-compatible backend.

`openai_backend` (`OpenAIBackend`: the client, retries with backoff, the pre-flight cost
estimate), `openai_wire` (the chat-completions wire format, pure functions), `ratelimit`
(the process's token buckets for requests and tokens per minute) and `usage` (the
thread-safe token and cost meter). The package imports none of them itself:
`vlm.query.make_backend("openai")` imports the backend when one is built, and the studies
read only `ratelimit`.
"""
