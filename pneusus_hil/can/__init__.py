"""The CAN layer of pneusus-hil: DBC codec, E2E Profile 2, receive monitor, transports, recording.

Only :mod:`pneusus_hil.can.codec` knows DBC message and signal names; every other module works
with the typed frames of :mod:`pneusus_hil.can.frames` and the :class:`~pneusus_hil.can.codec.
MessageSpec` of each message.
"""
