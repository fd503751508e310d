<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cugro_ros</name>
  <version>0.1.0</version>
  <description>ROS 2 node suite for continual offline RL with CuGRO (diffusion-based dual generative replay).</description>
  <maintainer email="dev@cugro-ros.invalid">cugro_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every module that cugro_ros/ and launch/ import is declared here by its rosdep key (a ROS 2
       Jazzy package name or a key of ros/rosdistro rosdep/python.yaml) or, where rosdistro has no
       key, named in a comment below; test/test_package_xml.py checks this against the imports, both
       ways. -->

  <!-- setup.py imports setuptools (ament_python builds with it). -->
  <buildtool_depend>python3-setuptools</buildtool_depend>

  <!-- ROS 2 Jazzy packages. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- the standard messages of a robot's topics (ros/standard_io.py, a node's io_mapping) -->
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <!-- launch/continual.launch.py -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <!-- Python packages with a key in rosdep/python.yaml. -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- torch: python3-pytorch-pip is a pip key (rosdep runs `pip install torch torchvision`,
       unpinned); scripts/setup.sh installs the pinned torch of requirements.txt instead. -->
  <exec_depend>python3-pytorch-pip</exec_depend>

  <!-- Imported, but with no rosdep key in rosdistro (rosdep/python.yaml and rosdep/base.yaml):
       these come from pip, pinned in requirements.txt, and rosdep does not install them.
         mujoco     - no python3-mujoco or python3-mujoco-pip key
         gymnasium  - no python3-gymnasium or python3-gymnasium-pip key (gym-pip is the old gym)
         mcap       - no python3-mcap or python3-mcap-pip key
         zstandard  - no python3-zstandard key (base.yaml's libzstd-dev is the C library only)
         lz4        - no python3-lz4 key (base.yaml's lz4 / liblz4-dev are the C library only)
         tensorboard - no python3-tensorboard key (only python3-tensorboardX-pip, another package);
                      the event-file writer behind torch.utils.tensorboard (core/metrics.py)
         rosbags    - no python3-rosbags key; reads rosbag2 bags for `cugro dataset import` and holds
                      the Jazzy message definitions a mapping file is checked against (core/bridge/);
                      the tests also use it as an independent reader and writer of MCAP files
       Not imported here but needed by gymnasium's Box2D environments (LunarLanderContinuous):
       Box2D (no python3 key) and pygame (requirements.txt). -->
  <!-- Optional, so not declared: the Minari export of `cugro dataset export` imports minari and
       h5py only when it runs (cugro_ros/core/data/minari_export.py); both are pinned in
       requirements.txt. minari has no rosdep key; h5py has python3-h5py. -->

  <test_depend>python3-pytest</test_depend>
  <!-- The tests drive the nodes with the standard command-line tools (test/ros_tools.py): ros2 launch,
       ros2 run, ros2 topic, ros2 param, ros2 service, ros2 node, ros2 pkg; skipped where they are missing -->
  <test_depend>ros2cli</test_depend>
  <test_depend>ros2launch</test_depend>
  <test_depend>ros2node</test_depend>
  <test_depend>ros2param</test_depend>
  <test_depend>ros2pkg</test_depend>
  <test_depend>ros2run</test_depend>
  <test_depend>ros2service</test_depend>
  <test_depend>ros2topic</test_depend>
  <!-- The other test and lint tools come from pip, pinned in requirements-dev.txt; rosdistro has no
       key for them: mcap_ros2 (mcap-ros2-support, imported by test/test_mcap_dataset.py),
       ruff (test/test_lint.py), import-linter (test/test_layers.py). colcon-common-extensions, also
       in requirements-dev.txt, builds the package (scripts/setup.sh); like every package, this one
       does not declare colcon itself. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
