"""rclpy glue: the `armangle_ik` node (ik_node.py), its parameters, conversions, diagnostics and motion worker.

Importing this package does not import rclpy; `ik_node` does.
"""
