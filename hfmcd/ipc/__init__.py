"""The control socket (layer L3): wire format (`protocol`), peer credentials
(`peercred`), the loop-polled server (`server`) and the client (`client`).

Users' description of the protocol: docs/operations.md, "Control socket".
"""
