<?xml version="1.0" encoding="UTF-8" ?>
<!-- Used only for the tests' stand-in nodes (fleet_helper.py): a new participant (each ros2
     CLI call) learns about an existing one at that one's next periodic announcement, every
     3 s by default; announcing every 0.2 s keeps the tests' discovery waits short and puts
     2.5 announcements into the listings' 0.5-s quiet window (with 0.5 s, a `param list`
     under load once listed only the newer of two helpers). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="fast_announce" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement><sec>0</sec><nanosec>200000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
