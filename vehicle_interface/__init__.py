"""What both processes share and neither owns: the MAVLink 2 fast path, the datagram transports (and, from
the lead, the config loader, the vehicle schema and the frame conversions). Imports neither sitl_plant nor
offboard_ctrl nor mission; both process packages import it."""
