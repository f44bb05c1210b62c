#!/usr/bin/env python3
"""A one-way delay line for TCP, used by the link-emulation test where the kernel has no netem
qdisc: listens on LISTEN_HOST:port for each port and forwards to TARGET_HOST:port, holding the
bytes that flow from the target back to the client for DELAY_MS (the server → operator direction
of a slow link). Client → server bytes pass undelayed. Stops by itself after --lifetime seconds.

    delay_relay.py LISTEN_HOST TARGET_HOST DELAY_MS PORT [PORT ...] [--lifetime S]
"""
import asyncio
import sys


async def pipe(reader, writer, delay_s):
    loop = asyncio.get_running_loop()
    try:
        while True:
            data = await reader.read(65536)
            if not data:
                break
            if delay_s > 0:
                # call_later with one delay keeps the order of the chunks.
                loop.call_later(delay_s, writer.write, data)
            else:
                writer.write(data)
                await writer.drain()
    except (ConnectionError, asyncio.CancelledError):
        pass
    finally:
        if delay_s > 0:
            await asyncio.sleep(delay_s)
        writer.close()


async def main():
    args = sys.argv[1:]
    lifetime = 120.0
    if "--lifetime" in args:
        i = args.index("--lifetime")
        lifetime = float(args[i + 1])
        del args[i:i + 2]
    listen, target, delay_ms, ports = args[0], args[1], float(args[2]), [int(p) for p in args[3:]]

    def handler(port):
        async def on_client(creader, cwriter):
            try:
                sreader, swriter = await asyncio.open_connection(target, port)
            except OSError:
                cwriter.close()
                return
            await asyncio.gather(pipe(creader, swriter, 0), pipe(sreader, cwriter, delay_ms / 1000.0))
        return on_client

    servers = [await asyncio.start_server(handler(p), listen, p) for p in ports]
    print("relay ready", flush=True)
    await asyncio.sleep(lifetime)
    for s in servers:
        s.close()


if __name__ == "__main__":
    asyncio.run(main())
