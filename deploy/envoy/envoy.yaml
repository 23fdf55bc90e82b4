# UNTESTED example (see README.md): Envoy v3 configuration routing vo.v1 gRPC
# calls to vo_server pods with session affinity on the x-vo-session header.
static_resources:
  listeners:
    - name: grpc
      address:
        socket_address: { address: 0.0.0.0, port_value: 50051 }
      filter_chains:
        - filters:
            - name: envoy.filters.network.http_connection_manager
              typed_config:
                "@type": type.googleapis.com/envoy.extensions.filters.network.http_connection_manager.v3.HttpConnectionManager
                stat_prefix: vo_grpc
                codec_type: AUTO
                # Streams are long: no idle cut-off shorter than a sequence.
                stream_idle_timeout: 300s
                http2_protocol_options:
                  connection_keepalive: { interval: 10s, timeout: 5s }
                route_config:
                  name: vo
                  virtual_hosts:
                    - name: vo
                      domains: ["*"]
                      routes:
                        - match: { prefix: "/vo.v1.VisualOdometry/" }
                          route:
                            cluster: vo_server
                            timeout: 0s
                            hash_policy:
                              # Calls of one session: always the same pod.
                              - header: { header_name: x-vo-session }
                                terminal: true
                              # CreateSession, ListSessions: by client.
                              - connection_properties: { source_ip: true }
                        - match: { prefix: "/" }
                          route: { cluster: vo_server, timeout: 10s }
                http_filters:
                  - name: envoy.filters.http.router
                    typed_config:
                      "@type": type.googleapis.com/envoy.extensions.filters.http.router.v3.Router
  clusters:
    - name: vo_server
      type: STRICT_DNS
      dns_refresh_rate: 5s
      lb_policy: RING_HASH
      ring_hash_lb_config: { minimum_ring_size: 1024 }
      typed_extension_protocol_options:
        envoy.extensions.upstreams.http.v3.HttpProtocolOptions:
          "@type": type.googleapis.com/envoy.extensions.upstreams.http.v3.HttpProtocolOptions
          explicit_http_config:
            http2_protocol_options:
              connection_keepalive: { interval: 10s, timeout: 5s }
      health_checks:
        - timeout: 2s
          interval: 5s
          unhealthy_threshold: 1
          healthy_threshold: 1
          grpc_health_check: {}
      load_assignment:
        cluster_name: vo_server
        endpoints:
          - lb_endpoints:
              - endpoint:
                  address:
                    socket_address:
                      address: vo-server.default.svc.cluster.local
                      port_value: 50051
