"""Links to hardware and other programs: what leaves the host and what comes in.

    servo_link  servo datagrams to the wing's microcontroller (UDP or serial), their
                format, sequence and watchdog (docs/servo_link.md)
    natnet/     irtrack as a NatNet server (Motive's protocol), with its own index
"""
