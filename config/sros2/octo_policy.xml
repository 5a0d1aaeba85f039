<?xml version="1.0" encoding="UTF-8"?>
<!-- SROS2 policy of the octo_ros node graph: N = 20 segments in /octo, one enclave per node.
     Written by scripts/sros2_policy.py (octo_ros/ros/sros2.py, where the choices are explained);
     README, section 'One commander, network scope, security'. -->
<policy version="0.2.0">
  <enclaves>
    <enclave path="/octo/simulator">
      <profiles>
        <profile ns="/octo" node="simulator">
          <topics publish="ALLOW">
            <topic>/clock</topic>
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>arm_markers</topic>
            <topic>segment_01/joint_states</topic>
            <topic>segment_02/joint_states</topic>
            <topic>segment_03/joint_states</topic>
            <topic>segment_04/joint_states</topic>
            <topic>segment_05/joint_states</topic>
            <topic>segment_06/joint_states</topic>
            <topic>segment_07/joint_states</topic>
            <topic>segment_08/joint_states</topic>
            <topic>segment_09/joint_states</topic>
            <topic>segment_10/joint_states</topic>
            <topic>segment_11/joint_states</topic>
            <topic>segment_12/joint_states</topic>
            <topic>segment_13/joint_states</topic>
            <topic>segment_14/joint_states</topic>
            <topic>segment_15/joint_states</topic>
            <topic>segment_16/joint_states</topic>
            <topic>segment_17/joint_states</topic>
            <topic>segment_18/joint_states</topic>
            <topic>segment_19/joint_states</topic>
            <topic>segment_20/joint_states</topic>
            <topic>simulator/reference</topic>
            <topic>simulator/tip_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>controller/path</topic>
            <topic>segment_01/leg_velocity_cmd</topic>
            <topic>segment_02/leg_velocity_cmd</topic>
            <topic>segment_03/leg_velocity_cmd</topic>
            <topic>segment_04/leg_velocity_cmd</topic>
            <topic>segment_05/leg_velocity_cmd</topic>
            <topic>segment_06/leg_velocity_cmd</topic>
            <topic>segment_07/leg_velocity_cmd</topic>
            <topic>segment_08/leg_velocity_cmd</topic>
            <topic>segment_09/leg_velocity_cmd</topic>
            <topic>segment_10/leg_velocity_cmd</topic>
            <topic>segment_11/leg_velocity_cmd</topic>
            <topic>segment_12/leg_velocity_cmd</topic>
            <topic>segment_13/leg_velocity_cmd</topic>
            <topic>segment_14/leg_velocity_cmd</topic>
            <topic>segment_15/leg_velocity_cmd</topic>
            <topic>segment_16/leg_velocity_cmd</topic>
            <topic>segment_17/leg_velocity_cmd</topic>
            <topic>segment_18/leg_velocity_cmd</topic>
            <topic>segment_19/leg_velocity_cmd</topic>
            <topic>segment_20/leg_velocity_cmd</topic>
          </topics>
          <services reply="ALLOW">
            <service>simulator/start</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_01">
      <profiles>
        <profile ns="/octo" node="segment_01">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_01/chain</topic>
            <topic>segment_01/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_01/joint_states</topic>
            <topic>segment_02/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_01/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_02">
      <profiles>
        <profile ns="/octo" node="segment_02">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_02/chain</topic>
            <topic>segment_02/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_01/chain</topic>
            <topic>segment_01/local_pose</topic>
            <topic>segment_02/joint_states</topic>
            <topic>segment_03/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_02/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_03">
      <profiles>
        <profile ns="/octo" node="segment_03">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_03/chain</topic>
            <topic>segment_03/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_02/chain</topic>
            <topic>segment_02/local_pose</topic>
            <topic>segment_03/joint_states</topic>
            <topic>segment_04/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_01/chain</topic>
            <topic>segment_03/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_04">
      <profiles>
        <profile ns="/octo" node="segment_04">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_04/chain</topic>
            <topic>segment_04/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_03/chain</topic>
            <topic>segment_03/local_pose</topic>
            <topic>segment_04/joint_states</topic>
            <topic>segment_05/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_02/chain</topic>
            <topic>segment_04/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_05">
      <profiles>
        <profile ns="/octo" node="segment_05">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_05/chain</topic>
            <topic>segment_05/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_04/chain</topic>
            <topic>segment_04/local_pose</topic>
            <topic>segment_05/joint_states</topic>
            <topic>segment_06/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_03/chain</topic>
            <topic>segment_05/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_06">
      <profiles>
        <profile ns="/octo" node="segment_06">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_06/chain</topic>
            <topic>segment_06/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_05/chain</topic>
            <topic>segment_05/local_pose</topic>
            <topic>segment_06/joint_states</topic>
            <topic>segment_07/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_04/chain</topic>
            <topic>segment_06/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_07">
      <profiles>
        <profile ns="/octo" node="segment_07">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_07/chain</topic>
            <topic>segment_07/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_06/chain</topic>
            <topic>segment_06/local_pose</topic>
            <topic>segment_07/joint_states</topic>
            <topic>segment_08/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_05/chain</topic>
            <topic>segment_07/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_08">
      <profiles>
        <profile ns="/octo" node="segment_08">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_08/chain</topic>
            <topic>segment_08/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_07/chain</topic>
            <topic>segment_07/local_pose</topic>
            <topic>segment_08/joint_states</topic>
            <topic>segment_09/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_06/chain</topic>
            <topic>segment_08/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_09">
      <profiles>
        <profile ns="/octo" node="segment_09">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_09/chain</topic>
            <topic>segment_09/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_08/chain</topic>
            <topic>segment_08/local_pose</topic>
            <topic>segment_09/joint_states</topic>
            <topic>segment_10/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_07/chain</topic>
            <topic>segment_09/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_10">
      <profiles>
        <profile ns="/octo" node="segment_10">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_10/chain</topic>
            <topic>segment_10/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_09/chain</topic>
            <topic>segment_09/local_pose</topic>
            <topic>segment_10/joint_states</topic>
            <topic>segment_11/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_08/chain</topic>
            <topic>segment_10/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_11">
      <profiles>
        <profile ns="/octo" node="segment_11">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_11/chain</topic>
            <topic>segment_11/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_10/chain</topic>
            <topic>segment_10/local_pose</topic>
            <topic>segment_11/joint_states</topic>
            <topic>segment_12/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_09/chain</topic>
            <topic>segment_11/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_12">
      <profiles>
        <profile ns="/octo" node="segment_12">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_12/chain</topic>
            <topic>segment_12/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_11/chain</topic>
            <topic>segment_11/local_pose</topic>
            <topic>segment_12/joint_states</topic>
            <topic>segment_13/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_10/chain</topic>
            <topic>segment_12/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_13">
      <profiles>
        <profile ns="/octo" node="segment_13">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_13/chain</topic>
            <topic>segment_13/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_12/chain</topic>
            <topic>segment_12/local_pose</topic>
            <topic>segment_13/joint_states</topic>
            <topic>segment_14/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_11/chain</topic>
            <topic>segment_13/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_14">
      <profiles>
        <profile ns="/octo" node="segment_14">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_14/chain</topic>
            <topic>segment_14/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_13/chain</topic>
            <topic>segment_13/local_pose</topic>
            <topic>segment_14/joint_states</topic>
            <topic>segment_15/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_12/chain</topic>
            <topic>segment_14/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_15">
      <profiles>
        <profile ns="/octo" node="segment_15">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_15/chain</topic>
            <topic>segment_15/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_14/chain</topic>
            <topic>segment_14/local_pose</topic>
            <topic>segment_15/joint_states</topic>
            <topic>segment_16/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_13/chain</topic>
            <topic>segment_15/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_16">
      <profiles>
        <profile ns="/octo" node="segment_16">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_16/chain</topic>
            <topic>segment_16/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_15/chain</topic>
            <topic>segment_15/local_pose</topic>
            <topic>segment_16/joint_states</topic>
            <topic>segment_17/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_14/chain</topic>
            <topic>segment_16/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_17">
      <profiles>
        <profile ns="/octo" node="segment_17">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_17/chain</topic>
            <topic>segment_17/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_16/chain</topic>
            <topic>segment_16/local_pose</topic>
            <topic>segment_17/joint_states</topic>
            <topic>segment_18/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_15/chain</topic>
            <topic>segment_17/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_18">
      <profiles>
        <profile ns="/octo" node="segment_18">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_18/chain</topic>
            <topic>segment_18/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_17/chain</topic>
            <topic>segment_17/local_pose</topic>
            <topic>segment_18/joint_states</topic>
            <topic>segment_19/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_16/chain</topic>
            <topic>segment_18/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_19">
      <profiles>
        <profile ns="/octo" node="segment_19">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_19/chain</topic>
            <topic>segment_19/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_18/chain</topic>
            <topic>segment_18/local_pose</topic>
            <topic>segment_19/joint_states</topic>
            <topic>segment_20/local_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_17/chain</topic>
            <topic>segment_19/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/segment_20">
      <profiles>
        <profile ns="/octo" node="segment_20">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>segment_20/chain</topic>
            <topic>segment_20/local_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>segment_19/chain</topic>
            <topic>segment_19/local_pose</topic>
            <topic>segment_20/joint_states</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_18/chain</topic>
            <topic>segment_20/pose_hint</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/tip_vision">
      <profiles>
        <profile ns="/octo" node="tip_vision">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>tip_vision/tip_pose</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>simulator/tip_pose</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/controller">
      <profiles>
        <profile ns="/octo" node="controller">
          <topics publish="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
            <topic>controller/target</topic>
            <topic>controller/tip_error</topic>
            <topic>segment_01/leg_velocity_cmd</topic>
            <topic>segment_01/pose_hint</topic>
            <topic>segment_02/leg_velocity_cmd</topic>
            <topic>segment_02/pose_hint</topic>
            <topic>segment_03/leg_velocity_cmd</topic>
            <topic>segment_03/pose_hint</topic>
            <topic>segment_04/leg_velocity_cmd</topic>
            <topic>segment_04/pose_hint</topic>
            <topic>segment_05/leg_velocity_cmd</topic>
            <topic>segment_05/pose_hint</topic>
            <topic>segment_06/leg_velocity_cmd</topic>
            <topic>segment_06/pose_hint</topic>
            <topic>segment_07/leg_velocity_cmd</topic>
            <topic>segment_07/pose_hint</topic>
            <topic>segment_08/leg_velocity_cmd</topic>
            <topic>segment_08/pose_hint</topic>
            <topic>segment_09/leg_velocity_cmd</topic>
            <topic>segment_09/pose_hint</topic>
            <topic>segment_10/leg_velocity_cmd</topic>
            <topic>segment_10/pose_hint</topic>
            <topic>segment_11/leg_velocity_cmd</topic>
            <topic>segment_11/pose_hint</topic>
            <topic>segment_12/leg_velocity_cmd</topic>
            <topic>segment_12/pose_hint</topic>
            <topic>segment_13/leg_velocity_cmd</topic>
            <topic>segment_13/pose_hint</topic>
            <topic>segment_14/leg_velocity_cmd</topic>
            <topic>segment_14/pose_hint</topic>
            <topic>segment_15/leg_velocity_cmd</topic>
            <topic>segment_15/pose_hint</topic>
            <topic>segment_16/leg_velocity_cmd</topic>
            <topic>segment_16/pose_hint</topic>
            <topic>segment_17/leg_velocity_cmd</topic>
            <topic>segment_17/pose_hint</topic>
            <topic>segment_18/leg_velocity_cmd</topic>
            <topic>segment_18/pose_hint</topic>
            <topic>segment_19/leg_velocity_cmd</topic>
            <topic>segment_19/pose_hint</topic>
            <topic>segment_20/leg_velocity_cmd</topic>
            <topic>segment_20/pose_hint</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
            <topic>controller/path</topic>
            <topic>segment_20/chain</topic>
            <topic>tip_vision/tip_pose</topic>
          </topics>
          <!-- fault path (bridging a silent segment) -->
          <topics subscribe="ALLOW">
            <topic>segment_19/chain</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
          <services request="ALLOW">
            <service>simulator/get_parameters</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/octo/operator">
      <profiles>
        <profile ns="/octo" node="operator">
          <topics publish="ALLOW">
            <topic>/parameter_events</topic>
            <topic>/rosout</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
          </topics>
          <services request="ALLOW">
            <service>simulator/describe_parameters</service>
            <service>simulator/get_parameter_types</service>
            <service>simulator/get_parameters</service>
            <service>simulator/get_type_description</service>
            <service>simulator/list_parameters</service>
            <service>simulator/set_parameters</service>
            <service>simulator/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
