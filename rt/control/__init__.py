"""The control plane: requests to a running plant on the Zenoh key `beips/control/<channel>` - the
queryable that answers them with the handler each op registers (`server`: the fault ops, the helm, the
live parameters) and the client that sends one (`client`, for `beips fault`, `beips helm`, `beips param`).

May import: rt.bus, rt.base.
"""
