#!/usr/bin/env bash
# make-fleet.sh - DDS Security (OMG DDS-Security 1.1, Cyclone DDS 0.10 builtin plugins) for a
# fabmap fleet: map servers (a primary and hot standbys), map-building robots and
# localize-only viewers.
#
# Usage:
#   deploy/security/make-fleet.sh OUTDIR [--servers server,...] [--robots robot-1,robot-2,...]
#                                 [--viewers viewer-1,...]
#                                 [--domain N | --domain MIN-MAX] [--partition P] [--days N]
#                                 [--org O] [--force | --reuse-ca]
#
#   --servers   map servers (default: server); only they may use the replication topics
#   --robots    map-building robots (default: robot-1)
#   --viewers   localize-only clients (default: none)
#   --domain    DDS domain id, or an inclusive range such as 60-69 (default 0); written into
#               the governance and every permissions grant: a participant on another domain
#               is refused (dds_create_participant fails)
#   --partition the DDS partition of the fabmap topics (default "fabmap", as server.yaml)
#   --days      validity of the certificates and the permissions (default 365)
#   --org       the O= of every subject (default "fabmap fleet")
#   --force     OUTDIR already holds a fleet: throw its CAs away and make everything anew
#               (every participant deployed with the old files is locked out)
#   --reuse-ca  OUTDIR already holds a fleet: keep its CAs and the existing participants'
#               keys and certificates, issue the missing ones (e.g. a new robot), rewrite and
#               re-sign the governance, the permissions and the Cyclone XMLs
#   Without --force or --reuse-ca the script refuses to touch an OUTDIR holding a CA.
#
# What it makes in OUTDIR (every path in the XMLs is absolute: generate the fleet where it
# will live, e.g. /etc/fabmap/security, or run it again there):
#   identity_ca.pem, identity_ca_key.pem        the fleet's identity CA (EC P-256, ECDSA-SHA256)
#   permissions_ca.pem, permissions_ca_key.pem  the CA that signs governance and permissions
#   governance.xml, governance.p7s              domain rules (signed S/MIME, text mode):
#       no unauthenticated participants, join access control, discovery/liveliness/RTPS
#       messages encrypted; topics "fabmap_*": discovery/liveliness protection, read and
#       write access control, metadata and data encrypted. Any other topic is refused.
#   for each participant NAME (each server, each robot, each viewer):
#     identity_NAME.pem, identity_NAME_key.pem  certificate "CN=NAME,O=<org>" from the identity CA
#     permissions_NAME.xml, permissions_NAME.p7s  what NAME may publish and subscribe, in the
#                                               partition, on the domain(s); default DENY:
#       server: publishes fabmap_reply, fabmap_vocabulary, fabmap_status;
#               subscribes fabmap_observation, fabmap_localize;
#               publishes and subscribes the replication topics fabmap_server, fabmap_log,
#               fabmap_catchup (a robot's or viewer's certificate cannot even create them)
#       robot:  publishes fabmap_observation, fabmap_localize;
#               subscribes fabmap_reply, fabmap_vocabulary, fabmap_status
#       viewer: publishes fabmap_localize;
#               subscribes fabmap_reply, fabmap_vocabulary, fabmap_status
#               (creating a writer - or even the topic - for fabmap_observation is refused)
#     cyclonedds-NAME.xml                      loopback transport as deploy/cyclonedds-loopback.xml
#                                               plus the Security section for NAME
#
# Use:
#   deploy/security/make-fleet.sh /etc/fabmap/security --robots robot-1,robot-2 --viewers tablet
#   export CYCLONEDDS_URI=file:///etc/fabmap/security/cyclonedds-server.xml   # the server
#   export CYCLONEDDS_URI=file:///etc/fabmap/security/cyclonedds-robot-1.xml  # robot-1
# A machine needs only identity_ca.pem, permissions_ca.pem, governance.p7s and its own
# identity_NAME*.pem, permissions_NAME.p7s and cyclonedds-NAME.xml; keep the two *_ca_key.pem
# off the robots. For a LAN, replace the <General>/<Discovery> of the XMLs with those of
# deploy/cyclonedds-lan.xml (the Security section stays as it is).
#
# Notes (Cyclone DDS 0.10.2):
#   - The plugin paths are absolute (Debian installs them outside the library search path;
#     Debian's libddsc also finds the bare default names "dds_security_auth" etc., but not
#     "libdds_security_auth.so").
#   - The permissions subject_name is written exactly as Cyclone prints the certificate's
#     subject (RFC 2253: "O=fabmap fleet,CN=robot-1"); Cyclone splits names on ',', '/' and
#     '|' and compares values byte for byte ("CN=robot-1, O=..." with a blank fails), so
#     names are restricted to [A-Za-z0-9._-].
#   - Creating a topic already needs a publish or subscribe grant for it: a viewer's
#     dds_create_topic("fabmap_observation") fails with DDS_RETCODE_NOT_ALLOWED_BY_SECURITY,
#     as does any topic outside "fabmap_*" (no governance rule) for everyone.
#   - The secure handshake delays matching by about 0.1-0.2 s on loopback: wait for the
#     match, as the fabmap client does.
#   - Not secret on the wire: SPDP (host and process name, pid) and, inside the
#     authentication handshake, each participant's certificate and permissions document.
set -euo pipefail

die() { echo "make-fleet.sh: $*" >&2; exit 1; }
usage() { sed -n '2,23p' "$0" | sed 's/^# \{0,1\}//'; exit "${1:-0}"; }

PLUGIN_DIR=${FABMAP_DDS_SECURITY_PLUGIN_DIR:-/usr/lib/x86_64-linux-gnu/libddsc0debian}

outdir="" servers="server" robots="robot-1" viewers="" domain="0" partition="fabmap" days="365"
org="fabmap fleet" mode="new"
while (($#)); do
  case "$1" in
    -h|--help) usage 0 ;;
    --servers) servers=${2?--servers needs a value}; shift 2 ;;
    --robots) robots=${2?--robots needs a value}; shift 2 ;;
    --viewers) viewers=${2?--viewers needs a value}; shift 2 ;;
    --domain) domain=${2?--domain needs a value}; shift 2 ;;
    --partition) partition=${2?--partition needs a value}; shift 2 ;;
    --days) days=${2?--days needs a value}; shift 2 ;;
    --org) org=${2?--org needs a value}; shift 2 ;;
    --force) mode="force"; shift ;;
    --reuse-ca) mode="reuse"; shift ;;
    -*) die "unknown option $1 (see --help)" ;;
    *) [[ -z $outdir ]] || die "one OUTDIR only (got '$outdir' and '$1')"; outdir=$1; shift ;;
  esac
done
[[ -n $outdir ]] || usage 2
command -v openssl >/dev/null || die "openssl not found"

# --- validate -------------------------------------------------------------------------------
[[ $days =~ ^[1-9][0-9]*$ ]] || die "--days must be a positive integer"
if [[ $domain =~ ^([0-9]+)-([0-9]+)$ ]]; then
  dmin=${BASH_REMATCH[1]} dmax=${BASH_REMATCH[2]}
  ((10#$dmin <= 10#$dmax && 10#$dmax <= 232)) || die "--domain range must be MIN-MAX within 0-232"
  domains_xml="<id_range><min>$((10#$dmin))</min><max>$((10#$dmax))</max></id_range>"
elif [[ $domain =~ ^[0-9]+$ ]]; then
  ((10#$domain <= 232)) || die "--domain must be 0-232"
  domains_xml="<id>$((10#$domain))</id>"
else
  die "--domain must be N or MIN-MAX"
fi
# Partition names go into XML and are fnmatch patterns for Cyclone: keep them plain.
[[ $partition =~ ^[A-Za-z0-9._-]+$ ]] || die "--partition must match [A-Za-z0-9._-]+"
# Cyclone's subject comparison splits on , / | and does not unescape: keep O= plain too.
[[ $org =~ ^[A-Za-z0-9._\ -]+$ && $org != " "* && $org != *" " ]] ||
  die "--org must match [A-Za-z0-9._ -]+ without leading/trailing blanks"

IFS=, read -r -a server_list <<<"$servers"
IFS=, read -r -a robot_list <<<"$robots"
IFS=, read -r -a viewer_list <<<"$viewers"
declare -A role=()
for n in "${server_list[@]}"; do
  [[ -n $n ]] || continue
  [[ $n =~ ^[A-Za-z0-9._-]+$ ]] || die "participant name '$n' must match [A-Za-z0-9._-]+"
  [[ -z ${role[$n]:-} ]] || die "participant name '$n' given twice"
  role[$n]=server
done
((${#role[@]} > 0)) || die "--servers needs at least one name"
for n in "${robot_list[@]}"; do
  [[ -n $n ]] || continue
  [[ $n =~ ^[A-Za-z0-9._-]+$ ]] || die "participant name '$n' must match [A-Za-z0-9._-]+"
  [[ -z ${role[$n]:-} ]] || die "participant name '$n' given twice"
  role[$n]=robot
done
for n in "${viewer_list[@]}"; do
  [[ -n $n ]] || continue
  [[ $n =~ ^[A-Za-z0-9._-]+$ ]] || die "participant name '$n' must match [A-Za-z0-9._-]+"
  [[ -z ${role[$n]:-} ]] || die "participant name '$n' given twice"
  role[$n]=viewer
done
names=()
for n in "${server_list[@]}" "${robot_list[@]}" "${viewer_list[@]}"; do
  if [[ -n $n ]]; then names+=("$n"); fi
done

for p in auth ac crypto; do
  [[ -f $PLUGIN_DIR/libdds_security_$p.so ]] ||
    echo "make-fleet.sh: warning: $PLUGIN_DIR/libdds_security_$p.so not found" \
         "(apt install libddsc0debian, or set FABMAP_DDS_SECURITY_PLUGIN_DIR)" >&2
done

mkdir -p "$outdir"
outdir=$(cd "$outdir" && pwd -P)
[[ $outdir != *[\<\>\&\"\']* ]] || die "OUTDIR must not contain < > & or quotes (it goes into XML)"
cd "$outdir"

if [[ -e identity_ca.pem || -e permissions_ca.pem ]]; then
  case $mode in
    new) die "$outdir already holds a fleet CA; use --reuse-ca to add participants or" \
             "--force to start over (which locks out every deployed participant)" ;;
    force) rm -f identity_ca.pem identity_ca_key.pem identity_ca.srl \
                 permissions_ca.pem permissions_ca_key.pem governance.xml governance.p7s \
                 identity_*.pem identity_*.csr permissions_*.xml permissions_*.p7s cyclonedds-*.xml ;;
    reuse) [[ -f identity_ca.pem && -f identity_ca_key.pem && -f permissions_ca.pem &&
              -f permissions_ca_key.pem ]] || die "--reuse-ca: a CA certificate or key is missing" ;;
  esac
fi

umask 077
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# EC P-256 keys (the builtin PKI-DH plugin accepts RSA 2048 and EC prime256v1 only).
genkey() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:prime256v1 -out "$1" 2>/dev/null; }

# --- the two CAs ----------------------------------------------------------------------------
make_ca() { # file-stem CN
  local stem=$1 cn=$2
  [[ -f $stem.pem ]] && return 0
  genkey "${stem}_key.pem"
  openssl req -new -x509 -sha256 -days "$((days + 365))" -key "${stem}_key.pem" -out "$stem.pem" \
    -subj "/O=$org/CN=$cn" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign,digitalSignature" \
    -addext "subjectKeyIdentifier=hash" >/dev/null
  echo "made $outdir/$stem.pem"
}
make_ca identity_ca "fabmap identity CA"
make_ca permissions_ca "fabmap permissions CA"

sign() { # in.xml out.p7s: S/MIME, text mode, signer certificate included (what Cyclone reads)
  openssl smime -sign -in "$1" -text -out "$2" -signer permissions_ca.pem \
    -inkey permissions_ca_key.pem
  openssl smime -verify -in "$2" -text -CAfile permissions_ca.pem -out /dev/null 2>/dev/null ||
    die "verification of $2 failed"
}

# --- governance -----------------------------------------------------------------------------
cat >governance.xml <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<!-- fabmap fleet governance: generated by deploy/security/make-fleet.sh. Sign it again
     (governance.p7s) after any change: Cyclone reads only the signed copy. -->
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>$domains_xml</domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>ENCRYPT</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>fabmap_*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
EOF
chmod 644 governance.xml
sign governance.xml governance.p7s
chmod 644 governance.p7s identity_ca.pem permissions_ca.pem

# --- participants ---------------------------------------------------------------------------
# Validity of the permissions, XML dateTime in UTC. not_before is 5 minutes in the past so
# that a peer whose clock is slightly behind does not reject a freshly made grant.
now=$(date -u +%s)
not_before=$(date -u -d "@$((now - 300))" +%Y-%m-%dT%H:%M:%SZ)
not_after=$(date -u -d "@$((now + days * 86400))" +%Y-%m-%dT%H:%M:%SZ)

topics_xml() { local t; for t in "$@"; do printf '            <topic>%s</topic>\n' "$t"; done; }
rule_xml() { # publish|subscribe topic...
  local kind=$1; shift
  cat <<EOF
        <$kind>
          <topics>
$(topics_xml "$@")
          </topics>
          <partitions><partition>$partition</partition></partitions>
        </$kind>
EOF
}

for n in "${names[@]}"; do
  if [[ ! -f identity_$n.pem || $mode != reuse ]]; then
    genkey "identity_${n}_key.pem"
    openssl req -new -sha256 -key "identity_${n}_key.pem" -subj "/CN=$n/O=$org" \
      -out "$tmp/$n.csr"
    printf '%s\n' "basicConstraints=critical,CA:FALSE" \
      "keyUsage=critical,digitalSignature,keyAgreement" \
      "subjectKeyIdentifier=hash" "authorityKeyIdentifier=keyid" >"$tmp/$n.ext"
    openssl x509 -req -sha256 -days "$days" -in "$tmp/$n.csr" -CA identity_ca.pem \
      -CAkey identity_ca_key.pem -CAcreateserial -CAserial "$tmp/serial" \
      -extfile "$tmp/$n.ext" -out "identity_$n.pem" 2>/dev/null
    chmod 644 "identity_$n.pem"
    echo "made $outdir/identity_$n.pem (${role[$n]})"
  fi
  openssl verify -CAfile identity_ca.pem "identity_$n.pem" >/dev/null ||
    die "identity_$n.pem does not verify against identity_ca.pem"

  # Exactly the string Cyclone's access control derives from the certificate.
  subject=$(openssl x509 -in "identity_$n.pem" -noout -subject -nameopt RFC2253)
  subject=${subject#subject=}

  case ${role[$n]} in
    server) pub=(fabmap_reply fabmap_vocabulary fabmap_status fabmap_server fabmap_log
                 fabmap_catchup)
            sub=(fabmap_observation fabmap_localize fabmap_server fabmap_log fabmap_catchup) ;;
    robot)  pub=(fabmap_observation fabmap_localize)
            sub=(fabmap_reply fabmap_vocabulary fabmap_status) ;;
    viewer) pub=(fabmap_localize)
            sub=(fabmap_reply fabmap_vocabulary fabmap_status) ;;
  esac
  cat >"permissions_$n.xml" <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<!-- fabmap fleet permissions of "$n" (${role[$n]}): generated by deploy/security/make-fleet.sh -->
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="$n">
      <subject_name>$subject</subject_name>
      <validity>
        <not_before>$not_before</not_before>
        <not_after>$not_after</not_after>
      </validity>
      <allow_rule>
        <domains>$domains_xml</domains>
$(rule_xml publish "${pub[@]}")
$(rule_xml subscribe "${sub[@]}")
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
EOF
  chmod 644 "permissions_$n.xml"
  sign "permissions_$n.xml" "permissions_$n.p7s"
  chmod 644 "permissions_$n.p7s"

  cat >"cyclonedds-$n.xml" <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS for fabmap participant "$n" (${role[$n]}) with DDS Security, on loopback
     (as deploy/cyclonedds-loopback.xml). Generated by deploy/security/make-fleet.sh:
       export CYCLONEDDS_URI=file://$outdir/cyclonedds-$n.xml -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface name="lo"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>
      <Peers><Peer Address="127.0.0.1"/></Peers>
    </Discovery>
    <Security>
      <Authentication>
        <Library path="$PLUGIN_DIR/libdds_security_auth.so"
                 initFunction="init_authentication" finalizeFunction="finalize_authentication"/>
        <IdentityCA>file://$outdir/identity_ca.pem</IdentityCA>
        <IdentityCertificate>file://$outdir/identity_$n.pem</IdentityCertificate>
        <PrivateKey>file://$outdir/identity_${n}_key.pem</PrivateKey>
      </Authentication>
      <AccessControl>
        <Library path="$PLUGIN_DIR/libdds_security_ac.so"
                 initFunction="init_access_control" finalizeFunction="finalize_access_control"/>
        <PermissionsCA>file://$outdir/permissions_ca.pem</PermissionsCA>
        <Governance>file://$outdir/governance.p7s</Governance>
        <Permissions>file://$outdir/permissions_$n.p7s</Permissions>
      </AccessControl>
      <Cryptographic>
        <Library path="$PLUGIN_DIR/libdds_security_crypto.so"
                 initFunction="init_crypto" finalizeFunction="finalize_crypto"/>
      </Cryptographic>
    </Security>
  </Domain>
</CycloneDDS>
EOF
  chmod 644 "cyclonedds-$n.xml"
done

echo "fleet in $outdir: domain $domain, partition '$partition', valid until $not_after"
for n in "${names[@]}"; do
  echo "  ${role[$n]} $n: export CYCLONEDDS_URI=file://$outdir/cyclonedds-$n.xml"
done
