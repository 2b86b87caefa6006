"""Conventions and plain-numpy building blocks: trajectory layout, quaternions, validation, risk maps.

Imports nothing of the package and no torch, cvxpy or ROS.
"""
