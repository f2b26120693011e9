"""The control plane: requests to a running plant on the Zenoh key `beips/control/<channel>` - the
queryable that answers them with the handler each op registers (`server`: the fault ops, the helm, the
live parameters), the client that sends one (`client`, for `beips fault`, `beips helm`, `beips param`)
and the per-run token every request carries (`token`: written 0600 into the record directory).

May import: rt.bus, rt.base.
"""
