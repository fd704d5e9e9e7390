"""Capture geometry: depth to cloud, cleaning, body frames from tags, registration, the mapping file.

The messages a source yields are in :mod:`softprop_data.records.messages`.
"""
