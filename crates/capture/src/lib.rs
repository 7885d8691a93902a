//! Read pcap/pcapng captures into UDP datagrams and write Ethernet/IPv4/UDP pcaps. No sockets.

#![forbid(unsafe_code)]
