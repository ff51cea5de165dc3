//! The live gateway: tokio tasks for SocketCAN, serial GNSS, navigation, CAN output and metrics.
