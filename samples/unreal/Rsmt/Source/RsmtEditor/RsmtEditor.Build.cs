using UnrealBuildTool;

public class RsmtEditor : ModuleRules
{
	public RsmtEditor(ReadOnlyTargetRules Target) : base(Target)
	{
		PCHUsage = PCHUsageMode.UseExplicitOrSharedPCHs;
		// AnimGraphNode_Base.h (AnimGraph) is in the public header and includes UnrealEd and
		// BlueprintGraph headers (K2Node, EdGraph), so all three are public dependencies.
		PublicDependencyModuleNames.AddRange(new string[] { "Core", "CoreUObject", "Engine", "AnimGraph", "AnimGraphRuntime", "BlueprintGraph", "UnrealEd", "Rsmt" });
	}
}
