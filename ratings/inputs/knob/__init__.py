"""The continuous-rating knob: the 100 Hz sampler and its sources.

``sampler`` holds :class:`~ratings.inputs.knob.sampler.Knob` (the sampler) and the source
interface; the sources are ``udp`` (a device on 127.0.0.1 with a handshake and a session
nonce, docs/knob-udp.md), ``keyboard`` (keys in the leader's console), ``linux_input`` (a
gamepad or USB knob axis through Linux evdev) and ``synthetic`` (simulated participants).
"""
