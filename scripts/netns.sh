#!/usr/bin/env bash
# Create / delete a pair of Linux network namespaces joined by one veth pair, so that ROS 2
# nodes in them discover and talk over a real (virtual) Ethernet link instead of loopback.
#
#   scripts/netns.sh create TAG [SUBNET]   # SUBNET = first three octets, default 10.213.<n>
#   scripts/netns.sh delete TAG
#   scripts/netns.sh show TAG              # addresses and packet counters of both ends
#
# TAG (1-8 characters [a-z0-9]) makes the names unique:
#   namespaces   mceirl_a_TAG, mceirl_b_TAG
#   interfaces   mia_TAG (in A, SUBNET.1/24), mib_TAG (in B, SUBNET.2/24)
# Each namespace holds only `lo` and its end of the veth; neither end is in the host's
# namespace, so nothing in them can reach the host's networks or any other address. Each
# namespace gets a route for 224.0.0.0/4 on its veth, for programs that pick the multicast
# interface from the routing table; Fast DDS does not need it (it sends its SPDP multicast,
# 239.255.0.1, on every interface itself: measured, discovery works without the route).
#
# Run nodes inside with `ip netns exec mceirl_a_TAG <command>`. Needs root (CAP_SYS_ADMIN +
# CAP_NET_ADMIN) and iproute2 (Debian: apt-get install -y iproute2). `create` cleans up
# after itself if a step fails; `delete` is idempotent (deleting a namespace also deletes the
# veth end in it, and with it the pair).
set -euo pipefail

die() { echo "netns.sh: ERROR: $*" >&2; exit 1; }

cmd="${1:-}"
tag="${2:-}"
[[ -n "$cmd" && -n "$tag" ]] || die "usage: $0 create|delete|show TAG [SUBNET]"
[[ "$tag" =~ ^[a-z0-9]{1,8}$ ]] || die "TAG must be 1-8 characters [a-z0-9], got '$tag'"
command -v ip >/dev/null || die "ip (iproute2) not found: apt-get install -y iproute2"

NS_A="mceirl_a_$tag"
NS_B="mceirl_b_$tag"
IF_A="mia_$tag"
IF_B="mib_$tag"

delete() {
  local rc=0
  for ns in "$NS_A" "$NS_B"; do
    if ip netns list | awk '{print $1}' | grep -qx "$ns"; then
      ip netns delete "$ns" || rc=1
    fi
  done
  # a half-created pair whose ends are still in the host namespace
  for ifc in "$IF_A" "$IF_B"; do
    if ip link show "$ifc" >/dev/null 2>&1; then
      ip link delete "$ifc" || rc=1
    fi
  done
  return $rc
}

case "$cmd" in
  create)
    subnet="${3:-}"
    if [[ -z "$subnet" ]]; then
      # a subnet derived from the tag (only used inside the two namespaces)
      n=$(( $(printf '%s' "$tag" | cksum | cut -d' ' -f1) % 250 + 1 ))
      subnet="10.213.$n"
    fi
    [[ "$subnet" =~ ^[0-9]{1,3}\.[0-9]{1,3}\.[0-9]{1,3}$ ]] || die "bad SUBNET '$subnet'"
    if ip netns list | awk '{print $1}' | grep -qxE "$NS_A|$NS_B"; then
      die "namespace $NS_A or $NS_B exists already (delete it first)"
    fi
    trap 'delete >/dev/null 2>&1 || true' ERR
    ip netns add "$NS_A"
    ip netns add "$NS_B"
    ip link add "$IF_A" type veth peer name "$IF_B"
    ip link set "$IF_A" netns "$NS_A"
    ip link set "$IF_B" netns "$NS_B"
    for side in A B; do
      if [[ $side == A ]]; then ns=$NS_A; ifc=$IF_A; ip4="$subnet.1"; else ns=$NS_B; ifc=$IF_B; ip4="$subnet.2"; fi
      ip -n "$ns" link set lo up
      ip -n "$ns" addr add "$ip4/24" dev "$ifc"
      ip -n "$ns" link set "$ifc" up
      ip -n "$ns" route add 224.0.0.0/4 dev "$ifc"
    done
    trap - ERR
    echo "$NS_A $IF_A $subnet.1"
    echo "$NS_B $IF_B $subnet.2"
    ;;
  delete)
    delete
    ;;
  show)
    for pair in "$NS_A:$IF_A" "$NS_B:$IF_B"; do
      ns=${pair%%:*}; ifc=${pair#*:}
      echo "== $ns"
      ip -n "$ns" -br addr
      ip -n "$ns" -s link show "$ifc"
    done
    ;;
  *)
    die "unknown command '$cmd' (create|delete|show)"
    ;;
esac
