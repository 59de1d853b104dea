"""The hardware boundary: CANopen master for CiA 402 drives and the gun node, and simulated devices."""
