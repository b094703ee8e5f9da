"""The network: simulated hosts (network namespaces joined by veth links on a private
bridge), fault injection on their links (packet loss, cut links), the Fast DDS
settings a run over a lossy network needs, and the system tools all that needs."""
