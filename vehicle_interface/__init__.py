"""What both processes agree on: the vehicle description, the frame conventions, the MAVLink 2 wire and its
transport, and how configuration files are read. Imported by `sitl_plant` and `offboard_ctrl`; imports neither.
"""
