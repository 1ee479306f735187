"""Helpers for the tests (not test modules; pytest collects nothing here): the service as a
subprocess or in-process, record files, profiles, the decision core on an in-memory history
(`service`, `core`); pyserial's `loop://` as a line with a counter at the far end
(`loop_line`); Mosquitto, an MQTT subscriber and plant profiles (`plant`); a stored state, the
page in-process, HTTP and server-sent events (`web`); a dialect's rewrite/refusal pair and the
`rs274` oracle (`gcode`); Hypothesis text without the codec table (`text`). Fixtures (`cli`,
`chromium`, `rs274`) are in tests/conftest.py."""
