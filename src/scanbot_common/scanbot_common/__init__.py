"""ScanBot shared utilities: message⇄numpy conversions, QoS profiles, DDS environment, test helpers."""
