"""CAN protocols: CANopen CiA 402 and user DBC files."""
