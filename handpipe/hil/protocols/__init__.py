"""CAN protocols: CANopen CiA 402, user DBC files, and what CAN error frames mean."""
