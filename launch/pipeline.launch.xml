<!--
  The pipeline of pipeline.launch.py in XML, for users who prefer XML:

    ros2 launch mce_irl_ros pipeline.launch.xml episodes:=5 output:=bags/run1 [serve:=true]

  simulator + demonstrator + recorder (-> the bag in output) and a live learner that learns
  once `episodes` episodes are complete, publishes learned_reward / reward_model and the
  visualization grids (recorded in the bag) and writes output/reward_model.safetensors.
  serve:=false: the learner exits once its model is published and saved, which shuts the launch
  down (the recorder gets SIGINT and closes its bag), exit 0. serve:=true: it serves until Ctrl-C.

  Differences from pipeline.launch.py (XML cannot run Python): the argument values are not checked
  before the nodes start (a bad task / algorithm, or an output that is not empty, is refused
  by the node concerned, exit 2, and that node's exit does not stop the launch), there is no
  params_file argument (edit the packaged config/<node>.yaml or use the Python file) and the
  recorder stores the task's default bag name.
-->
<launch>
  <arg name="episodes" default="40" description="expert episodes to record; the learner learns once they are complete"/>
  <arg name="task" default="point_mass" description="task of the simulator, demonstrator and learner (a task of mce_irl_ros.tasks.registry)"/>
  <arg name="algorithm" default="mce" description="the learner's algorithm (mce, me, airl, gcl, gan_gcl)"/>
  <arg name="output" default="bags/pipeline" description="bag directory to create (must not exist or be empty); the model is written into it as reward_model.safetensors"/>
  <arg name="serve" default="false" description="true: keep the learner serving until Ctrl-C; false: exit 0 once the model is learned, published and saved"/>
  <arg name="seed" default="0" description="seed of the simulator's first episode and of the demonstrator's sampler"/>

  <node pkg="mce_irl_ros" exec="simulator" name="simulator" output="screen">
    <param from="$(find-pkg-share mce_irl_ros)/config/simulator.yaml"/>
    <param name="task" value="$(var task)"/>
    <param name="num_episodes" value="$(var episodes)"/>
    <param name="seed" value="$(var seed)"/>
    <param name="wait_for_recorder" value="true"/>
    <!-- the demonstrator, and both the recorder and the learner on transition (volatile) -->
    <param name="wait_for_subscribers" value="[action, observation, 'transition:2']"/>
  </node>
  <node pkg="mce_irl_ros" exec="demonstrator" name="demonstrator" output="screen">
    <param from="$(find-pkg-share mce_irl_ros)/config/demonstrator.yaml"/>
    <param name="task" value="$(var task)"/>
    <param name="seed" value="$(var seed)"/>
  </node>
  <node pkg="mce_irl_ros" exec="recorder" name="recorder" output="screen">
    <param from="$(find-pkg-share mce_irl_ros)/config/recorder.yaml"/>
    <param name="output" value="$(var output)"/>
    <param name="topics" value="[joint_states, observation, action, transition, episode_event, evaluation/true_reward, reward_model, visualization/reward_grid, visualization/expert_visitation, visualization/policy_visitation]"/>
  </node>
  <node pkg="mce_irl_ros" exec="learner" name="learner" output="screen" on_exit="shutdown">
    <param from="$(find-pkg-share mce_irl_ros)/config/learner.yaml"/>
    <param name="task" value="$(var task)"/>
    <param name="algorithm" value="$(var algorithm)"/>
    <param name="live" value="true"/>
    <param name="relearn_every_episodes" value="$(var episodes)"/>
    <param name="output" value="$(var output)/reward_model.safetensors"/>
    <param name="exit_after_learning" value="$(not $(var serve))"/>
  </node>
</launch>
